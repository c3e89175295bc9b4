"""The gait-timing residual of the event-based scheduler (``GaitScheduler.set_timing``):
it moves touchdowns and swing lengths the way it says, the MPC's contact table predicts
the schedule it executes, its clamps keep the gait's legs in stance, and the compiled tick
runs it as its Python reference does."""

from __future__ import annotations

import numpy as np
import pytest
from reference_sense import reference_sense  # tests/controllers/reference_sense.py

from cheetah3_gym.controllers.gait import TIMING_OFFSET_MAX, GaitScheduler
from cheetah3_gym.controllers.interface import Residual, StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController
from cheetah3_gym.plant.simulator import Simulator

DT = 0.001
T_TROT = 0.5


def trot(seconds: float = 1.0) -> GaitScheduler:
    """A trot scheduler past its first cycles (the schedule alone: no contact estimate)."""
    s = GaitScheduler("trot", dt=DT)
    for _ in range(int(round(seconds / DT))):
        s.step()
    return s


def schedule(s: GaitScheduler, seconds: float) -> np.ndarray:
    """Scheduled contact of the next ``seconds``, one row a step."""
    out = np.zeros((int(round(seconds / DT)), 4), bool)
    for k in range(len(out)):
        s.step()
        out[k] = s.scheduled_contact
    return out


def touchdowns(sched_leg: np.ndarray) -> np.ndarray:
    """Step indices where a leg's scheduled contact rises."""
    return np.flatnonzero(np.diff(sched_leg.astype(int)) == 1) + 1


def segment_lengths(sched_leg: np.ndarray, value: bool) -> list[int]:
    """Lengths (steps) of the complete runs of ``value``."""
    x = sched_leg.astype(int)
    edges = np.flatnonzero(np.diff(x)) + 1
    return [b - a for a, b in zip(edges[:-1], edges[1:], strict=False) if bool(x[a]) == value]


@pytest.mark.parametrize("delta", [0.05, -0.05])
def test_an_offset_moves_the_legs_touchdowns_by_that_part_of_the_period(delta):
    ref, s = trot(), trot()
    # Swings 20 % shorter make room (double support) for FR's touchdown to move.
    assert s.set_timing([delta, 0.0, 0.0, 0.0], [-0.2] * 4) == 0
    assert np.array_equal(s.timing_residual[0], [delta, 0.0, 0.0, 0.0])
    r, a = schedule(ref, 2.0), schedule(s, 2.0)
    td_ref, td = touchdowns(r[:, 0]), touchdowns(a[:, 0])
    # Past the re-phasing (one cycle), every FR touchdown is delta · T later (earlier)
    # than the reference's nearest one.
    late = td_ref[(td_ref > 500) & (td_ref < 1900)]
    shift = np.array([td[np.argmin(np.abs(td - k))] - k for k in late]) * DT
    assert len(shift) >= 2
    assert shift == pytest.approx(np.full(len(shift), delta * T_TROT), abs=1.5 * DT)
    # The other legs touch down on schedule; every swing is 0.8 of the nominal 0.25 s.
    for i in (1, 2, 3):
        assert np.array_equal(touchdowns(a[:, i])[-3:], touchdowns(r[:, i])[-3:])
    for i in range(4):
        assert segment_lengths(a[:, i], False)[-2:] == pytest.approx([200, 200], abs=1.5)
    assert s.swing_duration.max() == pytest.approx(0.2)  # what the swing legs plan with
    assert s.stance_duration.max() == pytest.approx(0.3, abs=0.0251)


def test_the_contact_table_predicts_the_executed_schedule():
    s = trot(0.8)
    s.set_timing([0.04, -0.03, 0.0, 0.02], [-0.15, -0.1, -0.2, -0.1])
    assert s.timing_residual[0].any()  # accepted, not shrunk to nothing
    table = s.contact_table(1200, DT)
    stepped = np.zeros_like(table)
    stepped[0] = s.control_contact
    for k in range(1, len(table)):
        s.step()
        stepped[k] = s.control_contact
    assert np.array_equal(table, stepped)


def test_a_zero_residual_leaves_the_schedule_bit_for_bit():
    ref, s = trot(0.7), trot(0.7)
    assert s.set_timing(np.zeros(4), np.zeros(4)) == 0
    for _ in range(600):
        ref.step()
        s.step()
        assert np.array_equal(ref.state.segments, s.state.segments)
        assert np.array_equal(ref.state.outputs, s.state.outputs)
    # Held, then removed: the schedule re-phases back to the gait's own.
    s.set_timing([0.03, 0.0, 0.0, 0.0], [-0.2] * 4)
    schedule(s, 1.0)
    s.set_timing(np.zeros(4), np.zeros(4))
    assert not np.any(s.timing_residual)
    r, a = schedule(ref, 2.0), schedule(s, 2.0)
    assert np.array_equal(r[-500:], a[-500:])


def test_extreme_residuals_are_clamped_and_keep_two_legs_in_stance():
    s = trot(0.6)
    rng = np.random.default_rng(0)
    fewest, clamps = 4, []
    for _ in range(100):  # 2 s, a new ±10 residual every 20 ms
        a = rng.choice([-1.0, 1.0], size=8) * 10.0
        clamps.append(s.set_timing(a[:4] * 0.05, a[4:] * 0.1))
        d, k = s.timing_residual
        lo, hi = s.swing_scale_limits()
        assert np.all(np.abs(d) <= TIMING_OFFSET_MAX) and np.all((lo <= k) & (k <= hi))
        for _ in range(20):
            s.step()
            fewest = min(fewest, int(s.control_contact.sum()))
    assert fewest >= 2
    assert all(c >= 8 for c in clamps)  # every entry is over its limit
    assert s.timing_clamps == sum(clamps)


def test_a_residual_that_breaks_the_support_rule_is_shrunk_or_dropped():
    s = trot()
    # A later FR touchdown with nominal swings leaves one leg on the ground: refused.
    assert s.set_timing([0.1, 0.0, 0.0, 0.0], np.zeros(4)) == 1
    assert not np.any(s.timing_residual[0])
    # Longer swings in a trot mean flight: refused too, where the trot keeps two legs down.
    assert s.set_timing(np.zeros(4), [0.2] * 4) == 1
    assert not np.any(s.timing_residual[1])
    # A bound has flight anyway: longer swings are its own, within the segment limits.
    b = GaitScheduler("bound", dt=DT)
    assert b.set_timing(np.zeros(4), [0.1] * 4) == 0
    lo, hi = b.swing_scale_limits()
    assert hi == pytest.approx(np.full(4, 0.25 * 0.4 / 0.6))
    assert b.set_timing(np.zeros(4), [1.0] * 4) == 4
    assert b.timing_residual[1] == pytest.approx(hi)


def test_a_gait_change_applies_the_held_residual_under_the_new_gaits_limits():
    s = trot()
    s.set_timing([0.02, 0.0, 0.0, 0.0], [-0.25] * 4)
    assert s.timing_residual[1] == pytest.approx(np.full(4, -0.25))
    s.set_gait("walk")  # stance fraction 0.8: a quarter of a walk's swing is -0.25 too
    schedule(s, 3.0)
    assert s.timing_residual[1] == pytest.approx(np.full(4, -0.25))  # held through the change
    fewest = min(int(row.sum()) for row in schedule(s, 2.5))
    assert fewest >= 3  # the walk keeps three legs down, the residual with it
    s.set_gait("stand")  # no swing left to scale or move: every leg comes down and stays
    assert np.all(schedule(s, 2.0)[-500:])


@pytest.mark.parametrize(
    "offsets, scales, message",
    [
        (np.zeros(3), np.zeros(4), r"phase_offsets = array\(\[0\., 0\., 0\.\]\): expected four finite"),
        (
            np.zeros(4),
            [0.0, 0.0, np.nan, 0.0],
            r"swing_scale = \[0\.0, 0\.0, nan, 0\.0\]: expected four finite",
        ),
        ("0.1", np.zeros(4), r"phase_offsets = '0\.1': expected four"),
    ],
)
def test_bad_timing_residuals_are_refused(offsets, scales, message):
    s = trot(0.1)
    before = [a.copy() for a in s.state]
    with pytest.raises(ValueError, match=message):
        s.set_timing(offsets, scales)
    assert all(np.array_equal(a, b) for a, b in zip(s.state, before, strict=True))


def _closed_loop(residual: Residual, compiled: bool, ticks: int = 1100) -> tuple[np.ndarray, np.ndarray]:
    """A trot at 0.5 m/s from a stand, ``residual`` from 0.3 s on (from the start, the legs
    planted at reset would leave one leg down when it is taken up: it is refused then)."""
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(gait="trot"))
    if not compiled:  # stages 2-4 one call at a time (the compiled tick's reference)
        ctrl._sense = lambda reading, *_: reference_sense(ctrl, reading)
    reading = sim.reset(seed=2)
    ctrl.reset(reading)
    log, sched = [], []
    for t in range(ticks):
        out = ctrl.step(reading, StackCommand(0.5, 0.0, 0.0), residual if t >= 300 else None)
        log.append(
            np.concatenate([out.estimate.position, out.planned_forces.ravel(), out.command.data.ravel()])
        )
        sched.append(out.scheduled_contact.copy())
        reading = sim.step(out.command)
    assert np.array_equal(ctrl.gait.timing_residual[0], residual.phase_offsets)  # held, unclamped
    assert ctrl.diagnostics.gait_timing_clamps == 0
    return np.array(log), np.array(sched)


def test_the_compiled_tick_with_a_timing_residual_equals_the_reference_and_moves_the_schedule():
    residual = Residual(phase_offsets=[0.04, 0.0, 0.0, -0.02], swing_scale=[-0.15, -0.1, -0.15, -0.1])
    fast, fast_sched = _closed_loop(residual, True)
    slow, slow_sched = _closed_loop(residual, False)
    assert np.array_equal(fast, slow) and np.array_equal(fast_sched, slow_sched)
    _, ref_sched = _closed_loop(Residual(), True)
    # FR touches down 0.04 · 0.5 s = 20 ms later once it has re-phased, HL 10 ms earlier.
    for leg, shift in ((0, 0.02), (3, -0.01)):
        td, td_ref = touchdowns(fast_sched[:, leg]), touchdowns(ref_sched[:, leg])
        late = td_ref[(td_ref > 650) & (td_ref < 1080)]
        assert len(late) >= 1
        moved = np.array([td[np.argmin(np.abs(td - k))] - k for k in late]) * DT
        assert moved == pytest.approx(np.full(len(late), shift), abs=1.5 * DT)


def _trot_qpos(residual_fn, ticks: int = 600) -> np.ndarray:
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(gait="trot"))
    reading = sim.reset(seed=0)
    ctrl.reset(reading)
    for k in range(ticks):
        reading = sim.step(ctrl.step(reading, StackCommand(0.5), residual_fn(k)).command)
    return sim.data.qpos.copy()


def test_a_zero_timing_residual_fresh_every_tick_changes_nothing_and_a_tiny_one_does():
    ref = _trot_qpos(lambda k: None)
    zero = _trot_qpos(lambda k: Residual(phase_offsets=np.zeros(4), swing_scale=np.zeros(4)))
    tiny = _trot_qpos(lambda k: Residual(phase_offsets=np.full(4, 1e-6), swing_scale=np.full(4, -1e-6)))
    np.testing.assert_array_equal(zero, ref)
    assert not np.array_equal(tiny, ref)
