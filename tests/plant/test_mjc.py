"""MuJoCo's C structs from compiled code: the view of ``opt.disableflags`` that lets the compiled
leg loop switch the sensor stage (its stepping is held bit for bit to the Python loop's in
test_simulator), and the address table that hands a kernel its arrays in one argument."""

import ctypes

import mujoco
import numpy as np
import pytest
from numba import njit

from cheetah3_gym.plant.mjc import _option_struct, address_table, disableflags_view, f64_at, i32_at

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


@njit(cache=False)
def _add_through_table(table):
    """Doubles the float array of the table's first pair and adds 1 to the int array of
    its second; returns their sizes and sums after."""
    a, b = f64_at(table, 0), i32_at(table, 2)
    for i in range(a.shape[0]):
        a[i] *= 2.0
    for i in range(b.shape[0]):
        b[i] += 1
    return a.shape[0], b.shape[0], a.sum(), b.sum()


def test_the_address_table_views_the_arrays_it_was_built_from():
    """A kernel reads and writes the owner's arrays through the table: MjData's too."""
    data = mujoco.MjData(mujoco.MjModel.from_xml_string(XML))
    data.qpos[:] = np.arange(7.0)
    counts = np.array([3, 4], dtype=np.int32)
    table = address_table([data.qpos, counts])
    assert table.dtype == np.int64 and table.shape == (4,)
    assert _add_through_table(table) == (7, 2, 42.0, 9)
    assert np.array_equal(data.qpos, 2 * np.arange(7.0)) and np.array_equal(counts, [4, 5])


@pytest.mark.parametrize(
    "bad",
    [np.zeros((4, 3))[:, 0], np.zeros(3, dtype=np.float32), np.zeros(3, dtype=np.int64), [1.0, 2.0]],
    ids=["strided", "float32", "int64", "list"],
)
def test_the_address_table_refuses_what_it_cannot_view(bad):
    with pytest.raises(ValueError, match=r"arrays\[1\] = .*expected a C-contiguous float64 or int32 array"):
        address_table([np.zeros(2), bad])
