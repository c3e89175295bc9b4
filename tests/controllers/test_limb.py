"""Standing manoeuvres (paper Fig. 6b, 6c; ``controllers.limb``): a commanded body pose and a
leg turned above the body while three legs balance, in closed loop on the blind stack
(Kalman estimator, sensor noise), plus the manoeuvres' bookkeeping and refusals."""

import math

import numpy as np
import pytest

from cheetah3_gym.app.reproduce import exp_stand
from cheetah3_gym.controllers.limb import (
    LEG_ABOVE_BODY_DURATIONS as FIG6C_DURATIONS,
)
from cheetah3_gym.controllers.limb import (
    LEG_ABOVE_BODY_WAYPOINTS as FIG6C_WAYPOINTS,
)
from cheetah3_gym.controllers.limb import (
    BodyPose,
    LimbMotion,
    LimbMotionRun,
    leg_above_body,
)
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController
from cheetah3_gym.controllers.support_polygon import support_weights


@pytest.mark.slow
def test_a_leg_turns_above_the_body_on_three_legs():
    """Fig. 6c: the front-right leg goes straight up above the trunk, bends its knee both
    ways and comes back into the contact set; the trunk stays within a few degrees. Slow:
    the default run holds the same manoeuvre to the same bounds in the report's run (seed
    0; tests/app/test_reproduce.py::test_the_report_has_every_figure_and_table)."""
    r = exp_stand(limb=True, seed=1, hold_s=1.0)
    assert not r["fell"] and r["finished"]
    assert r["qp_failures"] == 0 and r["stand_fallbacks"] == 0
    assert r["highest_hip_rad"] < -2.9  # thigh within 14° of straight up
    assert r["knee_range_rad"][0] < -1.2 and r["knee_range_rad"][1] > 2.0
    assert r["joint_rms_error_rad"] < 0.05 and r["joint_max_error_rad"] < 0.1
    assert r["max_tilt_free_deg"] < 5.0 and r["max_tilt_deg"] < 6.0
    assert r["free_s"] == pytest.approx(sum(FIG6C_DURATIONS) + 1.0, abs=0.01)
    assert abs(r["final_height_m"] - r["start_height_m"]) < 0.01


@pytest.mark.parametrize("pose", [(0.3, 0.0, 0.0), (0.0, -0.3, 0.08)])
def test_a_commanded_body_pose_is_reached(pose):
    """Fig. 6b: roll or pitch of 0.3 rad (and a height offset) held on four feet, commanded
    after 1.5 s of standing (the errors as at 2.5 s, measured: roll 0.038 rad short)."""
    r = exp_stand(pose=pose, seed=2, start=1.5, hold_s=1.5)
    assert not r["fell"] and r["qp_failures"] == 0
    roll, pitch = math.radians(r["final_roll_deg"]), math.radians(r["final_pitch_deg"])
    assert roll == pytest.approx(pose[0], abs=0.04)
    assert pitch == pytest.approx(pose[1], abs=0.04)
    assert r["final_height_m"] - r["start_height_m"] == pytest.approx(pose[2], abs=0.02)


def test_the_polygon_sees_the_free_leg_lift_off_continuously():
    """Eq. (10)-(12): the free leg's weight Φ falls from 1 through ½ (lift-off) to 0 over the
    shift, without a jump, and rises back the same way after touchdown."""
    m = LimbMotion("FL", ((0.0, -1.0, 2.0),), (0.5,), shift_s=0.4, return_s=0.5)
    run = LimbMotionRun(m, np.zeros(3), dt=0.001)
    phase, sched = np.full(4, 0.5), np.ones(4, dtype=bool)
    weights, phases = [], []
    while not run.done:
        run.advance(np.array([0.0, -0.8, 1.7]), phase, sched)
        if run.done:
            break
        weights.append(support_weights(run.poly_phase, run.poly_scheduled)[1])
        phases.append(run.phase)
    w = np.array(weights)
    assert w[0] > 0.99 and np.max(np.abs(np.diff(w))) < 0.01
    n_shift = phases.count("shift")
    assert n_shift == 400 and phases.count("free") == 1000 and phases.count("return") == 400
    assert np.all(np.diff(w[:n_shift]) <= 1e-12)  # monotone down
    assert w[n_shift:-400].max() < 0.01
    assert np.all(np.diff(w[-400:]) >= -1e-12) and w[-1] > 0.99


def test_the_free_leg_path_rests_at_each_waypoint():
    wp = ((0.0, -1.0, 2.0), (0.2, -2.5, 0.5))
    m = LimbMotion("HR", wp, (0.5, 0.8), shift_s=0.1, return_s=0.6)
    stand = np.array([0.0, -0.9, 1.8])
    run = LimbMotionRun(m, stand, dt=0.001)
    start = np.array([0.01, -0.85, 1.75])
    seen = {}
    for k in range(int(round(m.duration / 0.001)) + 1):
        run.advance(start, np.full(4, 0.5), np.ones(4, dtype=bool))
        seen[k] = (run.q_des.copy(), run.qd_des.copy(), run.phase)
    # Lift-off at tick 100 from the measured angles; waypoints at ticks 600 and 1400; the
    # standing angles at tick 2000.
    assert np.allclose(seen[100][0], start)
    for tick, q in ((600, wp[0]), (1400, wp[1]), (1999, stand)):
        assert np.allclose(seen[tick][0], q, atol=1e-4), tick
        assert np.allclose(seen[tick][1], 0.0, atol=0.03), tick  # at rest (1 ms from the knot)
    assert seen[2000][2] == "return" and seen[2100][2] == "done"


def test_body_pose_and_limb_motion_refuse_bad_input():
    with pytest.raises(ValueError, match=r"roll = 0.8: expected within ±0.5"):
        BodyPose(roll=0.8)
    with pytest.raises(ValueError, match=r"height = nan: expected a finite number"):
        BodyPose(height=float("nan"))
    with pytest.raises(ValueError, match=r"roll_rate = 0.0: expected a positive rate"):
        BodyPose(roll_rate=0.0)
    with pytest.raises(ValueError, match=r"leg = 'XX': expected one of"):
        LimbMotion("XX", FIG6C_WAYPOINTS, FIG6C_DURATIONS)
    with pytest.raises(ValueError, match=r"waypoints has shape \(2,\): expected \(N, 3\)"):
        LimbMotion("FR", (0.0, 1.0), (1.0,))
    with pytest.raises(ValueError, match=r"expected one duration per waypoint \(6\)"):
        LimbMotion("FR", FIG6C_WAYPOINTS, (1.0,))
    with pytest.raises(ValueError, match=r"durations\[0\] = 0.01: expected at least 0.05 s"):
        LimbMotion("FR", ((0.0, 0.0, 1.0),), (0.01,))


def test_the_controller_refuses_manoeuvres_outside_a_stand():
    trot = LocomotionController(LocomotionConfig(gait="trot"))
    with pytest.raises(ValueError, match=r"gait = 'trot': a body pose needs a standing gait"):
        trot.set_body_pose(roll=0.2)
    with pytest.raises(ValueError, match=r"gait = 'trot': a limb motion needs a standing gait"):
        trot.start_limb_motion(LimbMotion("FR", FIG6C_WAYPOINTS, FIG6C_DURATIONS))
    stand = LocomotionController(LocomotionConfig(gait="stand", controller="qp"))
    with pytest.raises(ValueError, match=r"no tick has run yet"):
        stand.start_limb_motion(LimbMotion("FR", FIG6C_WAYPOINTS, FIG6C_DURATIONS))
    with pytest.raises(ValueError, match=r"expected a controllers.limb.LimbMotion"):
        stand.start_limb_motion("FR")
    # A walking gait sends the pose targets back to zero (approached at the same rates).
    stand.set_body_pose(roll=0.3, pitch=-0.2, height=0.05, roll_rate=0.2)
    assert stand.body_pose.roll == 0.3
    stand._set_gait("trot")
    assert (stand.body_pose.roll, stand.body_pose.pitch, stand.body_pose.height) == (0.0, 0.0, 0.0)
    assert stand.body_pose.roll_rate == 0.2


def test_a_gait_switch_waits_for_the_limb_motion():
    from cheetah3_gym.app.runner import RunSpec, make_env

    env = make_env(RunSpec(controller="qp", gait="stand", speed=0.0, duration=2.0, seed=0))
    try:
        env.reset(seed=0)
        env.step(None)
        stack = env.controller
        stack.start_limb_motion(LimbMotion("FR", FIG6C_WAYPOINTS, FIG6C_DURATIONS))
        with pytest.raises(ValueError, match=r"a limb motion of leg FR is already running"):
            stack.start_limb_motion(LimbMotion("HL", FIG6C_WAYPOINTS, FIG6C_DURATIONS))
        with pytest.raises(ValueError, match=r"gait = 'trot': a limb motion of leg FR is running"):
            stack._set_gait("trot")
        assert not stack.contact.enabled  # contact events are off during the manoeuvre
    finally:
        env.close()


def test_the_leg_above_body_path_mirrors_for_left_legs():
    right, left = leg_above_body("HR"), leg_above_body("FL")
    assert right.waypoints == FIG6C_WAYPOINTS and right.leg == "HR"
    for (ar, hr, kr), (al, hl, kl) in zip(right.waypoints, left.waypoints, strict=True):
        assert al == -ar and (hl, kl) == (hr, kr)
    with pytest.raises(ValueError, match=r"leg = 'front': expected one of"):
        leg_above_body("front")


def test_run_specs_refuse_manoeuvres_they_cannot_run():
    from cheetah3_gym.app.runner import RunSpec

    with pytest.raises(ValueError, match=r"lift_leg with gait = 'trot': expected a standing gait"):
        RunSpec(gait="trot", lift_leg="FR")
    with pytest.raises(ValueError, match=r"roll = 0.9: expected within ±0.5"):
        RunSpec(gait="stand", body_pose=(0.9, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"body_pose = \(0.1,\): expected \(roll rad, pitch rad, height m\)"):
        RunSpec(gait="stand", body_pose=(0.1,))
    with pytest.raises(ValueError, match=r"manoeuvre_time = 12.0: expected a time within the run"):
        RunSpec(gait="stand", lift_leg="FR", duration=10.0, manoeuvre_time=12.0)
    with pytest.raises(ValueError, match=r"body_pose and lift_leg together"):
        RunSpec(gait="stand", lift_leg="FR", body_pose=(0.0, 0.0, 0.0))


def test_a_manoeuvre_is_deterministic():
    """The same seed gives the same manoeuvre, to the bit (the pose commanded at 1 s, a
    0.5 s move and 0.1 s held)."""
    a = exp_stand(pose=(0.2, 0.1, 0.0), seed=3, start=1.0, hold_s=0.1)
    b = exp_stand(pose=(0.2, 0.1, 0.0), seed=3, start=1.0, hold_s=0.1)
    a.pop("frames"), b.pop("frames")
    assert a == b
