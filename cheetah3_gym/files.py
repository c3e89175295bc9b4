"""The project's one JSON encoder and one atomic file writer.

``jsonable(value)`` turns results (numpy scalars and arrays, tuples, dataclasses, NaN) into
plain JSON data; ``write_atomic(path, data)`` writes a file through a temporary file and a
rename, so that a reader never sees half of a leaderboard, card, checkpoint note or report.

Like ``cheetah3_gym.errors``, this module sits outside the layers (plant, controllers, envs,
scores, training, app): it imports only numpy and the standard library, so every layer may
import it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import secrets
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON data: numpy scalars and arrays to Python, tuples to lists,
    dict keys to strings, dataclasses to dicts, NaN and infinities to None (strict JSON has
    no NaN); anything else to its ``repr``."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (tuple, list)):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if value is None or isinstance(value, str):
        return value
    return repr(value)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` (text is encoded as UTF-8) to ``path`` through a temporary file in the
    same folder, flushed to disk, and a rename: ``path`` holds either its old content or all
    of the new, never half a file. Creates the folder; returns ``path`` as a ``Path``."""
    path = Path(path)
    if isinstance(data, str):
        raw = data.encode("utf-8")
    elif isinstance(data, (bytes, bytearray, memoryview)):
        raw = bytes(data)
    else:
        raise TypeError(f"write_atomic {str(path)!r}: {type(data).__name__} data: expected str or bytes")
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:  # a fresh name; mode 0o666 less the umask, as open() would give
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


__all__ = ["jsonable", "write_atomic"]
