"""Reading what a submitter wrote: regular files only, capped reads, bounded JSON nesting,
text that encodes as UTF-8, and no control characters on the way to a terminal or the store.

Every file a submission brings (the ONNX graph, its sidecar, a protocol file given by path)
is read through :func:`read_regular_file`: a directory, a FIFO (opening one blocks), a
device (a symlink to ``/dev/zero`` reads forever) or a file larger than its cap is refused
with one line before anything is parsed. JSON goes through :func:`load_json`, which refuses
nesting deeper than :data:`MAX_JSON_DEPTH` (Python's parser recurses, and gives up with
``RecursionError`` on 200,000 nested brackets: that is caught, and shallower nesting is
measured on the parsed value) and strings that do not encode as UTF-8 (a lone
surrogate such as ``"\\ud800"`` is valid JSON, but SQLite, HTML and the terminal cannot
hold it). :func:`clean_text` removes terminal control characters (``ESC``, C1 controls,
bidirectional overrides) from any text that came from a submission: sidecar strings, ONNX
error messages and node names.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

MAX_JSON_DEPTH = 64
"""Deepest nesting of objects and arrays accepted in a submitted JSON file (a sidecar's is 3)."""
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def clean_text(text: str) -> str:
    """``text`` with every control character (C0 and C1, ``DEL``, bidirectional marks and
    overrides) replaced by a space: safe to print on a terminal on one line and to store."""
    return _CONTROL.sub(" ", text)


def clean_json(value: Any) -> Any:
    """``value`` (parsed JSON) with :func:`clean_text` applied to every string and key."""
    if isinstance(value, str):
        return clean_text(value)
    if isinstance(value, list):
        return [clean_json(v) for v in value]
    if isinstance(value, dict):
        return {clean_text(k): clean_json(v) for k, v in value.items()}
    return value


def read_regular_file(path: str | Path, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of ``path``, refusing (``ValueError``, one line) anything but a regular file
    of at most ``max_bytes``: the file is opened without blocking and checked on its open
    descriptor, so a FIFO or a device swapped in after a check is refused too."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {what}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the {what} ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path}: {_kind(st.st_mode)}: expected the {what} as a regular file")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as e:
        raise ValueError(f"{path}: cannot read the {what} ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{path}: {_kind(st.st_mode)}: expected the {what} as a regular file")
        if st.st_size > max_bytes:
            raise ValueError(f"{path}: {what} of {st.st_size} bytes: expected at most {max_bytes}")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise ValueError(
                    f"{path}: {what} of more than {max_bytes} bytes: expected at most {max_bytes}"
                )
        return b"".join(chunks)
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def json_depth(value: Any) -> int:
    """Deepest nesting of objects and arrays in parsed JSON ``value`` (0 for a scalar),
    without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (list, dict)):
            d += 1
            deepest = max(deepest, d)
            stack.extend((c, d) for c in (v.values() if isinstance(v, dict) else v))
    return deepest


def check_utf8(value: Any, where: str) -> None:
    """Raise ``ValueError`` unless every string (and key) in ``value`` encodes as UTF-8."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError as e:
            bad = value[e.start : e.end].encode("unicode_escape").decode("ascii")
            raise ValueError(
                f"{where}: text holds {bad!r} at character {e.start}, which is not a Unicode "
                "character (a lone surrogate): expected text that encodes as UTF-8"
            ) from None
    elif isinstance(value, list):
        for i, v in enumerate(value):
            check_utf8(v, f"{where}[{i}]")
    elif isinstance(value, dict):
        for k, v in value.items():
            check_utf8(k, f"{where} key")
            check_utf8(v, f"{where}.{clean_text(k)}")


def load_json(data: bytes, where: str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse submitted JSON ``data``: UTF-8, nesting at most ``max_depth``, every string
    encodable as UTF-8; ``ValueError`` (one line) otherwise."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{where}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    try:
        value = json.loads(text)
    except ValueError as e:  # JSONDecodeError, or an integer of more than 4300 digits
        raise ValueError(f"{where}: not valid JSON ({e})") from None
    except RecursionError:  # the C parser gives up at the interpreter's recursion limit, fast
        raise ValueError(f"{where}: JSON nested too deep: expected at most {max_depth} levels") from None
    depth = json_depth(value)
    if depth > max_depth:
        raise ValueError(f"{where}: JSON nested {depth} levels deep: expected at most {max_depth}")
    check_utf8(value, where)
    return value
