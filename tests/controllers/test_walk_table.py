"""The MPC walking tick's array table (``plant.addresses``, ``walk_table``): the compiled
views over an ``array_table`` are the arrays themselves, the table's entry point
(``_mpc_walk_kernel``) gives the tuple form's (``_mpc_walk_tuples``) numbers to the bit,
and the table follows the reading's arrays when they change."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from cheetah3_gym.controllers import locomotion, locomotion_kernels
from cheetah3_gym.controllers.interface import StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionController
from cheetah3_gym.plant.addresses import array_table, f64_1d, f64_2d, f64_3d, i64_1d
from cheetah3_gym.plant.simulator import Simulator


@njit(cache=False)
def _views(table):
    return f64_1d(table, 0), f64_2d(table, 1), f64_3d(table, 2), i64_1d(table, 3)


def test_table_views_are_the_arrays_themselves():
    a = np.arange(5.0)
    b = np.arange(12.0).reshape(4, 3)
    c = np.arange(24.0).reshape(2, 3, 4)
    d = np.arange(7, dtype=np.int64)
    table = array_table((a, b, c, d))
    assert table.tolist()[:8] == [a.ctypes.data, 5, 1, 1, b.ctypes.data, 4, 3, 1]
    views = _views(table)
    for mine, view in zip((a, b, c, d), views, strict=True):
        assert view.shape == mine.shape and view.dtype == mine.dtype
        assert view.ctypes.data == mine.ctypes.data
        assert np.array_equal(view, mine)
    views[0][2] = -1.0  # the same memory: a write shows in the owner's array
    views[3][6] = -7
    assert a[2] == -1.0 and d[6] == -7


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(3, dtype=np.float32),
        np.zeros((4, 3))[:, 0],
        np.zeros((2, 2, 2, 2)),
        [0.0, 1.0],
        np.zeros(3, bool),
    ],
    ids=["float32", "strided", "4-d", "list", "bool"],
)
def test_array_table_refuses_what_it_cannot_address(bad):
    with pytest.raises(ValueError, match=r"(?s)arrays\[1\] = .*C-contiguous float64 or int64 array of 1 to 3"):
        array_table((np.zeros(3), bad))


def _walking(ctrl, sim, reading, ticks, command):
    rows = []
    for _ in range(ticks):
        out = ctrl.step(reading, command)
        rows.append(
            np.concatenate([out.estimate.position, out.planned_forces.ravel(), out.command.data.ravel()])
        )
        reading = sim.step(out.command)
    return np.array(rows), reading


def test_the_table_entry_point_equals_the_tuple_form_bit_for_bit(monkeypatch):
    """Every walking tick through ``_mpc_walk_kernel``'s table gives what
    ``_mpc_walk_tuples`` gives on the tuples the table was built from (each tick run on
    both, the tuple form's state and outputs compared after the table's)."""
    calls = []
    table_kernel, tuple_kernel = locomotion_kernels._mpc_walk_kernel, locomotion_kernels._mpc_walk_tuples

    def both(table, held, previous, flags, record, plane, command, plan, mpc, prm, planned):
        ctrl = calls[0]
        state = [a.copy() for a in ctrl._walk_table[2]] + [h.copy() for h in _held_arrays(held)]
        rec2, planned2 = record.copy(), planned.copy()
        plane2 = (plane[0].copy(), plane[1].copy())
        result = table_kernel(table, held, previous, flags, record, plane, command, plan, mpc, prm, planned)
        after = [a.copy() for a in ctrl._walk_table[2]] + [h.copy() for h in _held_arrays(held)]
        for a, s in zip(list(ctrl._walk_table[2]) + _held_arrays(held), state, strict=True):
            a[...] = s  # back to the state before the tick, for the tuple form
        reading = ctrl._reading_raw
        cf = ctrl.command_filter.kernel_state
        legs = ctrl._walk_legs
        expected = tuple_kernel(
            reading,
            ctrl._walk_sense,
            previous,
            flags,
            rec2,
            plane2,
            (*cf, *command),
            plan,
            (mpc[0], mpc[1], legs),
            prm,
            (planned2, ctrl.command.data),
        )
        for a, s in zip(list(ctrl._walk_table[2]) + _held_arrays(held), after, strict=True):
            assert a.tobytes() == s.tobytes()
        assert rec2.tobytes() == record.tobytes() and planned2.tobytes() == planned.tobytes()
        assert plane2[1].tobytes() == plane[1].tobytes()
        assert repr(expected) == repr(result)
        calls.append(result[1])
        return result

    monkeypatch.setattr(locomotion, "_mpc_walk_kernel", both)
    sim = Simulator()
    ctrl = LocomotionController()
    calls.append(ctrl)
    reading = sim.reset(seed=5)
    ctrl.reset(reading)
    _walking(ctrl, sim, reading, 400, StackCommand(0.8, 0.0, 0.2, gait="trot"))
    assert calls[1:].count(2) > 300


def _held_arrays(held) -> list:
    out = []
    for h in held:
        if isinstance(h, tuple):
            out += _held_arrays(h)
        elif isinstance(h, np.ndarray):
            out.append(h)
    return out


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
