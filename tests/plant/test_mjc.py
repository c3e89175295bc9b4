"""MuJoCo's C structs from compiled code: the view of ``opt.disableflags`` that lets the compiled
leg loop switch the sensor stage (its stepping is held bit for bit to the Python loop's in
test_simulator)."""

import ctypes

import mujoco
import numpy as np
import pytest

from cheetah3_gym.plant.mjc import _option_struct, disableflags_view

XML = '<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>'


def test_the_option_struct_follows_the_bindings_field_order_and_size():
    """The ctypes mjOption has the bindings' fields in their order, and its array fields
    sit where the bindings' numpy views of them do (relative to gravity)."""
    model = mujoco.MjModel.from_xml_string(XML)
    option = _option_struct()
    assert tuple(name for name, _ in option._fields_) == model.opt._all_fields
    base = model.opt.gravity.ctypes.data - option.gravity.offset
    for name in model.opt._floatarray_fields:
        assert getattr(model.opt, name).ctypes.data == base + getattr(option, name).offset, name


def test_disableflags_view_reads_and_writes_the_models_field():
    model = mujoco.MjModel.from_xml_string(XML)
    model.opt.enableflags = 0
    view = disableflags_view(model)
    assert view.shape == (1,) and view.dtype == np.int32 and view.flags.writeable
    sensor = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    view[0] = sensor  # compiled code writes it
    assert model.opt.disableflags == sensor and model.opt.enableflags == 0
    model.opt.disableflags = sensor | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # the bindings write it
    assert view[0] == model.opt.disableflags
    view[0] = 0
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data)
    assert model.opt.disableflags == 0 and model.opt.enableflags == 0


def test_disableflags_view_refuses_a_layout_it_cannot_confirm(monkeypatch):
    """A description whose offsets are not the bindings' is refused, not written through."""
    model = mujoco.MjModel.from_xml_string(XML)
    model.opt.disableflags = 0
    model.opt.wind[:] = 0.0  # what the wrong offset finds: disableflags' value
    fields = [("gravity", ctypes.c_double * 3), ("disableflags", ctypes.c_int)]  # wind is between
    wrong = type("mjOption", (ctypes.Structure,), {"_fields_": fields})
    monkeypatch.setattr("cheetah3_gym.plant.mjc._option_struct", lambda: wrong)
    with pytest.raises(RuntimeError, match="disableflags is not where"):
        disableflags_view(model)
    assert model.opt.disableflags == 0 and np.all(model.opt.wind == 0.0)  # left as it was
