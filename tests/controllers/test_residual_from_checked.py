"""``Residual.from_checked``: the residual of arrays checked by the caller is the one the
checking constructor builds, field for field and bit for bit; what it cannot take fails."""

from __future__ import annotations

import numpy as np
import pytest

from cheetah3_gym.controllers.interface import ZERO_RESIDUAL, Residual

FIELDS = {
    "forces": (4, 3),
    "footholds": (4, 2),
    "apex": (4,),
    "torques": (12,),
    "phase_offsets": (4,),
    "swing_scale": (4,),
}


@pytest.mark.parametrize(
    "given",
    [
        ("forces",),
        ("footholds", "apex"),
        ("torques",),
        ("phase_offsets", "swing_scale", "apex"),
        tuple(FIELDS),
    ],
)
def test_from_checked_is_the_checked_residual(given):
    rng = np.random.default_rng(len(given))
    fields = {name: rng.normal(size=FIELDS[name]) for name in given}
    want = Residual(**{k: v.copy() for k, v in fields.items()})
    got = Residual.from_checked(**fields)
    for name, shape in FIELDS.items():
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == shape and a.dtype == np.float64
        assert a.tobytes() == b.tobytes()
        assert not a.flags.writeable
        if name in given:
            assert a is fields[name]  # taken as it is, not copied
        else:
            assert a is getattr(ZERO_RESIDUAL, name)


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"forces": np.zeros((4, 2))}, r"(?s)Residual\.forces = .*float64 array of shape \(4, 3\)"),
        ({"apex": np.zeros(4, dtype=np.float32)}, r"(?s)Residual\.apex = .*float64 array of shape \(4,\)"),
        ({"torques": [0.0] * 12}, r"(?s)Residual\.torques = .*float64 array of shape \(12,\)"),
        ({"force": np.zeros((4, 3))}, r"from_checked\(force=\.\.\.\): expected fields of Residual"),
    ],
)
def test_from_checked_refuses_what_it_cannot_take(fields, match):
    with pytest.raises(ValueError, match=match):
        Residual.from_checked(**fields)
