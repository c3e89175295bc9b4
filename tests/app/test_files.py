"""``cheetah3_gym.files``: the one JSON encoder and the one atomic writer of the project."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from cheetah3_gym import files


@dataclasses.dataclass
class _Point:
    x: float
    tags: tuple


def test_jsonable_gives_strict_json_of_numpy_tuples_dataclasses_and_nan():
    value = {
        1: np.float32(0.5),
        "ints": (np.int64(3), 4),
        "flags": [np.bool_(True), False],
        "array": np.array([[1.0, np.nan]]),
        "point": _Point(np.float64(math.inf), ("a",)),
        "none": None,
        "other": object,
    }
    out = files.jsonable(value)
    assert out == {
        "1": 0.5,
        "ints": [3, 4],
        "flags": [True, False],
        "array": [[1.0, None]],
        "point": {"x": None, "tags": ["a"]},
        "none": None,
        "other": repr(object),
    }
    assert type(out["flags"][0]) is bool and type(out["ints"][0]) is int
    json.dumps(out, allow_nan=False)


def test_write_atomic_writes_text_and_bytes_and_never_half_a_file(tmp_path, monkeypatch):
    path = tmp_path / "sub" / "card.json"
    assert files.write_atomic(path, "é\n") == path and path.read_bytes() == "é\n".encode()
    files.write_atomic(str(path), b"\x00new")
    assert path.read_bytes() == b"\x00new"
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask  # as open() would make it

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        files.write_atomic(path, b"half")
    assert path.read_bytes() == b"\x00new" and os.listdir(path.parent) == ["card.json"]
    with pytest.raises(TypeError, match=r"card.json': int data: expected str or bytes"):
        files.write_atomic(path, 3)
