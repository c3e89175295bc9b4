"""Every registered gait in closed loop on the blind stack (Kalman estimator, contact
detection, sensor noise): short runs that fall, or miss the speed, if the gait is broken.

The speeds are inside each gait's measured range (``cheetah3 reproduce``'s gait table and
``benchmarks/stack_cases.py``), not at its top."""

import math

import pytest

from cheetah3_gym.app.runner import RunSpec, run_flat
from cheetah3_gym.controllers.gait import GAITS

#: gait → (speed m/s, largest roll/pitch allowed, °)
CASES = {
    "trot": (1.0, 10.0),
    "trot-run": (1.7, 10.0),
    "bound": (1.5, 25.0),
    "gallop": (2.0, 15.0),
    "pace": (1.0, 15.0),
    "pronk": (1.0, 12.0),
    "walk": (0.4, 8.0),
}

#: gait → (duration, settle_s), s: 2 s measured, after the stand, the 1 s ramp and 1 s to
#: settle. The gallop's window is 2.5 s, after 1.5 s: with one leg's stance halved its
#: touchdown detection (0.88 against the 0.9 bound) is out of bounds over the longer window
#: only (0.96 over 2 s); the other gaits fail a leg's half-period offset over 2 s where they
#: fail it over 2.5 s.
RUN_S = {"gallop": (6.0, 3.5)}


def test_every_moving_gait_has_a_case():
    assert set(CASES) == {n for n, g in GAITS.items() if not g.is_standing}


@pytest.mark.parametrize("gait", sorted(CASES))
def test_gait_holds_its_speed_on_the_blind_stack(gait):
    speed, tilt = CASES[gait]
    duration, settle_s = RUN_S.get(gait, (5.0, 3.0))
    m = run_flat(RunSpec(gait=gait, speed=speed, duration=duration, settle_s=settle_s, seed=1))
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < tilt
    assert m.velocity_rmse_mps < 0.1 + 0.1 * speed
    assert m.solver_failures == 0
    p = m.extra["perception"]
    assert p["velocity_rmse_mps"] < 0.15
    assert p["touchdown_detected"] > 0.9 and p["liftoff_detected"] > 0.9
    assert abs(p["touchdown_delay_ms"]) < 20.0
    # Precision is lowest in the gallop (0.83-0.86 measured: with 120 ms stances the
    # detector's phase prior calls touchdown a few ms early); 0.96-0.99 in the others.
    assert p["contact_precision"] > 0.8 and p["contact_recall"] > 0.9


@pytest.mark.parametrize(
    "schedule,speed",
    [
        ((("gallop", 4.0), ("trot-run", 6.5)), 2.0),
        # Slow: the same blend between two gaits as the gallop's case above (and the trot to
        # walk below), at a lower speed.
        pytest.param((("pronk", 4.0), ("trot", 6.5)), 1.0, marks=pytest.mark.slow),
    ],
)
def test_gait_transitions_at_a_shared_speed(schedule, speed):
    m = run_flat(
        RunSpec(
            gait="trot",
            speed=speed,
            duration=8.5,
            settle_s=3.0,
            seed=2,
            gait_schedule=tuple((t, g) for g, t in schedule),
        )
    )
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 20.0
    assert math.isfinite(m.velocity_rmse_mps) and m.velocity_rmse_mps < 0.35


def test_a_kick_while_trotting_is_recovered_when_the_reference_goes_with_it():
    """MPC paper: kicks over 1 m/s sideways recovered within about 10° of roll and pitch.
    A 300 N sideways push for 0.2 s (≈ 1.3 m/s) during a 1 m/s trot, with the reference
    re-anchored at the robot's motion while the velocity error exceeds 0.5 m/s. At this push
    time the tasks' reference (the option off) is tripped over its outer legs (measured:
    roll past 60°, and 5.3° with the option); without the option the outcome depends on the
    gait phase of the push. Without the option the robot is down by 5.6 s; the run ends a
    second after the push."""
    m = run_flat(
        RunSpec(
            gait="trot",
            speed=1.0,
            duration=6.0,
            push_n=300.0,
            push_time=5.0,
            walking_push_speed=0.5,
            seed=0,
        )
    )
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 10.0


def test_walking_push_speed_is_checked():
    from cheetah3_gym.controllers.locomotion import LocomotionConfig

    for bad in (-0.1, math.nan, "fast", True):
        with pytest.raises(ValueError, match="walking_push_speed"):
            LocomotionConfig(walking_push_speed=bad)


def test_trot_to_walk_keeps_two_feet_down_through_the_transition():
    """Switched at this instant with the default 1 s blend, the schedule leaves one leg on
    the ground for about 0.2 s and the robot falls (measured: tilt past 35°); the scheduler's
    choice of transition time keeps it walking (2.4°). The fall is over by 6.5 s (28° at 6 s)."""
    m = run_flat(
        RunSpec(gait="trot", speed=0.4, duration=6.5, settle_s=3.0, gait_schedule=((4.0, "walk"),), seed=0)
    )
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 10.0


@pytest.mark.slow
def test_the_bound_holds_the_hardware_speed_on_its_schedule():
    """MPC paper: bound at 2.5 m/s. With contact events the bound's hard touchdowns read as
    early contacts and re-phase its legs (3 of 4 seeds fell, measured); on its schedule
    alone (``schedule_only_gaits``) it holds. Slow: the default run holds the bound at
    1.5 m/s (test_gait_holds_its_speed_on_the_blind_stack[bound], on its schedule alone) and
    the switch itself (test_schedule_only_gaits_is_checked_and_switches_the_detector)."""
    m = run_flat(RunSpec(gait="bound", speed=2.5, duration=12.0, settle_s=5.0, seed=1))
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 30.0
    assert m.mean_speed_mps > 1.8


def test_schedule_only_gaits_is_checked_and_switches_the_detector():
    from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController

    with pytest.raises(ValueError, match="schedule_only_gaits"):
        LocomotionConfig(schedule_only_gaits=("canter",))
    with pytest.raises(ValueError, match="schedule_only_gaits"):
        LocomotionConfig(schedule_only_gaits=["bound"])
    ctrl = LocomotionController(LocomotionConfig(gait="trot"))
    assert ctrl._use_events() and ctrl.contact.enabled
    ctrl._set_gait("bound")
    assert not ctrl._use_events() and not ctrl.contact.enabled
    ctrl._set_gait("trot")
    assert ctrl._use_events() and ctrl.contact.enabled
    off = LocomotionController(LocomotionConfig(gait="trot", contact_detection=False))
    off._set_gait("trot")
    assert not off.contact.enabled  # built off, stays off
