"""The MPC walking tick's array table (``plant.addresses``, ``walk_table``): the compiled
views over an ``array_table`` are the arrays themselves, the table's entry point
(``_mpc_walk_kernel``) gives the tuple form's (``_mpc_walk_tuples``) numbers to the bit,
and the table follows the reading's arrays when they change."""

from __future__ import annotations

import numpy as np
import pytest
from numba import carray, from_dtype, njit

from cheetah3_gym.controllers import locomotion, locomotion_kernels
from cheetah3_gym.controllers.interface import StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionController
from cheetah3_gym.controllers.locomotion_kernels import TICK_PARAMS
from cheetah3_gym.plant.addresses import (
    address,
    array_table,
    bool_1d,
    f64_1d,
    f64_2d,
    f64_3d,
    i64_1d,
    pointer_intrinsic,
)
from cheetah3_gym.plant.simulator import Simulator

_TICK = pointer_intrinsic(from_dtype(TICK_PARAMS))


@njit(cache=False)
def _views(table):
    record = carray(_TICK(address(table, 5)), 1)
    return f64_1d(table, 0), f64_2d(table, 1), f64_3d(table, 2), i64_1d(table, 3), bool_1d(table, 4), record


def test_table_views_are_the_arrays_themselves():
    a = np.arange(5.0)
    b = np.arange(12.0).reshape(4, 3)
    c = np.arange(24.0).reshape(2, 3, 4)
    d = np.arange(7, dtype=np.int64)
    e = np.array([True, False, True])
    f = np.zeros(1, dtype=TICK_PARAMS)
    f[0]["gait_dt"] = 0.25
    table = array_table((a, b, c, d, e, f))
    assert table.tolist()[:8] == [a.ctypes.data, 5, 1, 1, b.ctypes.data, 4, 3, 1]
    views = _views(table)
    for mine, view in zip((a, b, c, d, e, f), views, strict=True):
        assert view.shape == mine.shape and view.dtype == mine.dtype
        assert view.ctypes.data == mine.ctypes.data
        assert view.tobytes() == mine.tobytes()
    views[0][2] = -1.0  # the same memory: a write shows in the owner's array
    views[3][6] = -7
    views[4][1] = True
    assert a[2] == -1.0 and d[6] == -7 and e.all() and views[5][0]["gait_dt"] == 0.25


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(3, dtype=np.float32),
        np.zeros((4, 3))[:, 0],
        np.zeros((2, 2, 2, 2)),
        [0.0, 1.0],
        np.zeros(3, np.int32),
    ],
    ids=["float32", "strided", "4-d", "list", "int32"],
)
def test_array_table_refuses_what_it_cannot_address(bad):
    with pytest.raises(
        ValueError, match=r"(?s)arrays\[1\] = .*C-contiguous float64, int64, bool or record array of 1 to 3"
    ):
        array_table((np.zeros(3), bad))


def test_the_table_entry_point_equals_the_tuple_form_bit_for_bit(monkeypatch):
    """Every walking tick through ``_mpc_walk_kernel``'s table gives what
    ``_mpc_walk_tuples`` gives on the tuples the table was built from: each tick run on
    both from the same state, the states the two leave and their outputs compared."""
    stages = []
    table_kernel, tuple_kernel = locomotion_kernels._mpc_walk_kernel, locomotion_kernels._mpc_walk_tuples
    sim = Simulator()
    ctrl = LocomotionController()

    def both(table, lengths, previous, flags, record, plane, command, plan, mpc, planned):
        state = ctrl._walk_table[2]
        before = [a.copy() for a in state]
        record2, planned2, plane2 = record.copy(), planned.copy(), (plane[0], plane[1].copy())
        result = table_kernel(table, lengths, previous, flags, record, plane, command, plan, mpc, planned)
        after = [a.copy() for a in state]
        for a, b in zip(state, before, strict=True):
            a[...] = b  # the state before the tick, for the tuple form
        expected = tuple_kernel(
            ctrl._reading_raw,
            ctrl._walk_sense,
            previous,
            flags,
            record2,
            plane2,
            (*ctrl.command_filter.kernel_state, *command),
            plan,
            (mpc[0], mpc[1], ctrl._walk_legs),
            ctrl._mpc_tick_params,
            (planned2, ctrl.command.data),
        )
        assert [_bits(a) for a in state] == [_bits(a) for a in after]
        assert record2.tobytes() == record.tobytes() and planned2.tobytes() == planned.tobytes()
        assert plane2[1].tobytes() == plane[1].tobytes()
        assert repr(expected) == repr(result)
        stages.append(result[1])
        return result

    monkeypatch.setattr(locomotion, "_mpc_walk_kernel", both)
    reading = sim.reset(seed=5)
    ctrl.reset(reading)
    for _ in range(400):
        reading = sim.step(ctrl.step(reading, StackCommand(0.8, 0.0, 0.2, gait="trot")).command)
    assert stages.count(2) > 300


def _bits(a: np.ndarray) -> bytes:
    """The array's values as bytes (a record array's fields, not its padding)."""
    if a.dtype.names is None:
        return a.tobytes()
    return b"".join(a[name].tobytes() for name in a.dtype.names)


def test_walk_table_refuses_an_array_of_another_layout():
    """An array of another dtype or dimension than the kernel reads is refused by name
    (read by address, it would be misread)."""
    ctrl = LocomotionController()
    ctrl.step(Simulator().reset(seed=0))
    args = (ctrl._reading_raw, ctrl._walk_sense, ctrl.command_filter.kernel_state, ctrl._walk_legs)
    assert len(locomotion_kernels.walk_table(*args, ctrl.command.data, ctrl._mpc_tick_params)[2]) == 35
    with pytest.raises(ValueError, match=r"(?s)walk_table array 34 = .*expected a 1-D"):
        locomotion_kernels.walk_table(*args, ctrl.command.data, ctrl._tick_params)
    with pytest.raises(ValueError, match=r"(?s)walk_table array 22 = .*expected a 3-D float64 array"):
        locomotion_kernels.walk_table(*args, ctrl.command.data[0], ctrl._mpc_tick_params)


def test_the_table_follows_new_reading_arrays(monkeypatch):
    """A reading whose arrays are new (a copy each tick) gives the same commands as the
    simulator's own reading: the table is rebuilt over the new arrays each tick, and once
    an episode for the simulator's reading."""
    builds = []
    build = locomotion.walk_table

    def counted(*args):
        builds.append(1)
        return build(*args)

    monkeypatch.setattr(locomotion, "walk_table", counted)
    runs, counts = [], []
    for copy in (False, True):
        sim = Simulator()
        ctrl = LocomotionController()
        reading = sim.reset(seed=2)
        ctrl.reset(reading)
        builds.clear()
        rows = []
        for _ in range(300):
            r = reading
            if copy:
                arrays = (reading.gyro, reading.accel, reading.q, reading.qd, reading.tau)
                r = type(reading)(reading.time, *(x.copy() for x in arrays))
            out = ctrl.step(r, StackCommand(0.6, gait="trot"))
            rows.append(out.command.data.copy())
            reading = sim.step(out.command)
        runs.append(np.array(rows))
        counts.append(len(builds))
    assert counts[0] == 1 and counts[1] > 200
    assert runs[0].tobytes() == runs[1].tobytes()
