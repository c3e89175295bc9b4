"""The site's file writer: every file atomic, then readable by others (mode 0644 less the
umask)."""

from __future__ import annotations

import os
from pathlib import Path

from cheetah3_gym.files import write_atomic


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write(path: Path, data: bytes, mask: int) -> None:
    """Atomic write, then mode 0644 less the umask."""
    write_atomic(path, data)
    os.chmod(path, 0o644 & ~mask)
