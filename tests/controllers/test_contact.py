"""Tests for probabilistic contact detection (paper Sec. III-A, ref. [11])."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.controllers.contact import (
    ContactDetector,
    ContactDetectorConfig,
    ContactDetectorState,
    ContactEstimate,
    contact_views,
    estimate_foot_forces,
    phase_contact_prior,
)
from cheetah3_gym.controllers.gait import ContactState, GaitScheduler
from cheetah3_gym.plant.kinematics import LegKinematics
from cheetah3_gym.plant.params import nominal_joint_angles

DT = 0.001
APEX = 0.08


def nominal_measurements(s: GaitScheduler, rng: np.random.Generator):
    """Foot height and normal force consistent with the schedule: a sine swing to APEX,
    a stance force that ramps up in 5 ms to 250 N and down over the last 10 ms, noise on
    both, and up to 25 N of apparent force from the swinging leg's own dynamics."""
    sc = s.scheduled_contact
    phase = s.phase
    height = np.where(sc, 0.0, APEX * np.sin(np.pi * phase))
    t_in = phase * s.stance_duration
    t_left = (1.0 - phase) * s.stance_duration
    ramp = np.minimum(1.0, np.minimum(t_in / 0.005, t_left / 0.010))
    force = np.where(sc, 250.0 * ramp, 25.0 * np.sin(2 * np.pi * phase))
    height = height + rng.normal(0.0, 0.002, 4)
    force = force + rng.normal(0.0, 5.0, 4)
    return height, force


def closed_loop(seconds, gait="trot", modify=None, seed=0, detector=None):
    """Detector → scheduler loop on synthetic measurements; ``modify(s, k, h, f)`` may
    change the measurements. Returns the scheduler and lists of estimates and states."""
    rng = np.random.default_rng(seed)
    s = GaitScheduler(gait)
    det = detector or ContactDetector()
    ests, scheds, states = [], [], []
    phases = []
    for k in range(int(round(seconds / DT))):
        phases.append(s.phase.copy())
        h, f = nominal_measurements(s, rng)
        if modify is not None:
            h, f = modify(s, k, h, f)
        est = det.update_from_scheduler(s, h, f)
        ests.append(est)
        scheds.append(s.scheduled_contact.copy())
        s.step(est.contact)
        states.append(s.contact_state.copy())
    closed_loop.phases = np.array(phases)
    return s, ests, np.array(scheds), np.array(states)


# --- models ----------------------------------------------------------------------------


def test_phase_prior_follows_eq_10_11():
    sched = np.array([True, True, False, False])
    pr = phase_contact_prior(sched, np.array([0.5, 0.0, 0.5, 0.0]))
    np.testing.assert_allclose(pr, [1.0, 0.5, 0.0, 0.5], atol=1e-9)
    # explicit eq. (10) at φ = 0.03 with σ = 0.05
    phi, r = 0.03, 0.05 * math.sqrt(2)
    k_c = 0.5 * (math.erf(phi / r) + math.erf((1 - phi) / r))
    k_s = 0.5 * (2 + math.erf(-phi / r) + math.erf((phi - 1) / r))
    pr = phase_contact_prior(np.array([True, False, True, False]), np.full(4, phi))
    np.testing.assert_allclose(pr, [k_c, k_s, k_c, k_s], rtol=1e-12)
    assert 0.5 < k_c < 1.0 and 0.0 < k_s < 0.5


def test_fusion_equals_the_kalman_update():
    cfg = ContactDetectorConfig()
    det = ContactDetector(cfg)
    rng = np.random.default_rng(3)
    for _ in range(50):
        sched = rng.random(4) < 0.5
        est = det.update(
            sched,
            rng.random(4),
            np.full(4, 0.25),
            np.full(4, 0.25),
            rng.normal(0, 0.05, 4),
            rng.normal(80, 80, 4),
        )
        for i in range(4):
            # x̄ = π, P̄ = Σ_φ; y = (Pz, Pf) = C x + v, C = [1, 1]ᵀ, R = diag(Σ_z, Σ_f)
            C = np.ones((2, 1))
            R = np.diag([cfg.height_variance, cfg.force_variance])
            P = np.array([[cfg.prior_variance]])
            K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
            y = np.array([est.height_probability[i], est.force_probability[i]])
            x = est.phase_prior[i] + (K @ (y - C[:, 0] * est.phase_prior[i]))[0]
            assert est.probability[i] == pytest.approx(x, abs=1e-12)
            P_post = ((np.eye(1) - K @ C) @ P)[0, 0]
            assert det.posterior_variance == pytest.approx(P_post, rel=1e-12)


def test_height_and_force_models():
    det = ContactDetector()
    z = np.array([0.0, 0.02, -0.02, 0.06])
    f = np.array([50.0, 0.0, 100.0, 35.0])
    est = det.update(np.ones(4, bool), np.full(4, 0.5), np.full(4, 0.25), np.full(4, 0.25), z, f)
    np.testing.assert_allclose(est.height_probability, np.exp(-0.5 * (z / 0.02) ** 2))
    expected_f = [0.5 * (1 + math.erf((v - 50.0) / (15.0 * math.sqrt(2)))) for v in f]
    np.testing.assert_allclose(est.force_probability, expected_f)
    assert est.force_probability[0] == pytest.approx(0.5)


def test_probabilities_stay_in_unit_interval():
    det = ContactDetector()
    rng = np.random.default_rng(1)
    for _ in range(2000):
        est = det.update(
            rng.random(4) < 0.5,
            rng.random(4),
            rng.random(4) + 0.01,
            rng.random(4) + 0.01,
            rng.normal(0, 1.0, 4) * 10.0 ** rng.integers(-3, 3),
            rng.normal(0, 1.0, 4) * 10.0 ** rng.integers(-1, 5),
        )
        for arr in (est.probability, est.phase_prior, est.height_probability, est.force_probability):
            assert np.all((arr >= 0.0) & (arr <= 1.0))
    assert isinstance(est, ContactEstimate) and est.contact.dtype == bool


def test_bad_inputs_raise():
    det = ContactDetector()
    ok = dict(
        scheduled_contact=np.ones(4, bool),
        phase=np.full(4, 0.5),
        stance_duration=np.full(4, 0.25),
        swing_duration=np.full(4, 0.25),
        foot_height=np.zeros(4),
        normal_force=np.full(4, 100.0),
    )
    det.update(**ok)
    for key in ("phase", "foot_height", "normal_force", "stance_duration"):
        bad = dict(ok)
        arr = np.array(ok[key], dtype=float)
        arr[2] = np.nan
        bad[key] = arr
        with pytest.raises(ValueError, match=f"{key}.*finite"):
            det.update(**bad)
    with pytest.raises(ValueError, match=r"foot_height shape \(3,\)"):
        det.update(**{**ok, "foot_height": np.zeros(3)})
    with pytest.raises(ValueError, match="phase"):
        det.update(**{**ok, "phase": np.full(4, 1.5)})
    with pytest.raises(ValueError, match="contact_off"):
        ContactDetectorConfig(contact_on=0.3, contact_off=0.5)
    with pytest.raises(ValueError, match="force_sigma"):
        ContactDetectorConfig(force_sigma=0.0)


# --- behaviour on synthetic gaits ---------------------------------------------------------


@pytest.mark.parametrize("gait", ["trot", "bound", "gallop", "walk"])
def test_nominal_gait_gives_no_false_events(gait):
    s, ests, scheds, states = closed_loop(3.0, gait=gait)
    early = np.array([e.early_touchdown for e in ests])
    late = np.array([e.late_touchdown for e in ests])
    shat = np.array([e.contact for e in ests])
    assert not early.any() and not late.any()
    assert not np.isin(states, [ContactState.EARLY_CONTACT, ContactState.LATE_CONTACT]).any()
    # the estimate follows the schedule except for a few ms at each transition
    mismatch = (shat != scheds).mean()
    assert mismatch < 0.03, mismatch
    prob = np.array([e.probability for e in ests])
    mid = (closed_loop.phases > 0.1) & (closed_loop.phases < 0.9)
    mid[:1300] = False  # the first stance is the planted start
    assert np.all(prob[mid & scheds] > 0.9) and np.all(prob[mid & ~scheds] < 0.3)


def test_obstacle_mid_swing_is_flagged_early_within_a_few_ms():
    hit = {}

    def obstacle(s, k, h, f):
        # FR's foot meets an obstacle at 60 % of a swing, after the first second
        if s.time > 1.0 and not s.scheduled_contact[0] and s.swing_phase[0] >= 0.6 and "k" not in hit:
            hit["k"] = k
        if "k" in hit and s.scheduled_contact[0]:
            hit["stance"] = True
        # on the obstacle until the scheduled lift-off after it, then nominal again
        if "k" in hit and not (hit.get("stance") and not s.scheduled_contact[0]):
            dt_hit = (k - hit["k"]) * DT
            h = h.copy()
            f = f.copy()
            h[0] = 0.002
            f[0] = min(250.0, 20000.0 * dt_hit)  # 20 N/ms force rise
        return h, f

    s, ests, scheds, states = closed_loop(1.6, modify=obstacle)
    k0 = hit["k"]
    flagged = [k for k in range(k0, len(ests)) if ests[k].early_touchdown[0]]
    assert flagged and flagged[0] - k0 <= 5
    assert not any(e.early_touchdown[0] for e in ests[:k0])
    # the scheduler took it as an early contact and used the leg for support
    assert states[flagged[0], 0] == ContactState.EARLY_CONTACT
    assert np.all(states[flagged[0] : flagged[0] + 20, 0] == ContactState.EARLY_CONTACT)
    # other legs saw no events
    assert not any(e.early_touchdown[1:].any() or e.late_touchdown[1:].any() for e in ests)


def test_step_up_onto_a_stair_is_seen_by_force_alone():
    # the foot lands 18 cm above the assumed ground: height says "no contact", force says yes
    det = ContactDetector()
    for _ in range(5):  # mid-swing, in the air
        det.update(
            np.zeros(4, bool),
            np.full(4, 0.4),
            np.full(4, 0.25),
            np.full(4, 0.25),
            np.full(4, 0.1),
            np.zeros(4),
        )
    flagged = None
    for k in range(20):
        est = det.update(
            np.zeros(4, bool),
            np.full(4, 0.6 + k * 0.004),
            np.full(4, 0.25),
            np.full(4, 0.25),
            np.array([0.178, 0.1, 0.1, 0.1]),
            np.array([min(250.0, 20.0 * (k + 1)), 0, 0, 0]),
        )
        if est.early_touchdown[0] and flagged is None:
            flagged = k
    assert flagged is not None and flagged <= 6
    assert not est.contact[1:].any()


def test_stance_foot_still_in_the_air_is_flagged_late():
    cfg = ContactDetectorConfig()
    found = {}

    def step_down(s, k, h, f):
        # after 1 s, HL's ground is 10 cm lower: at its scheduled touchdown the foot is
        # still 6 cm above the ground and carries no force, for 40 ms
        h, f = h.copy(), f.copy()
        if s.time > 1.0 and s.scheduled_contact[3] and "td" not in found and s.stance_phase[3] < 0.01:
            found["td"] = k
        if "td" in found and k - found["td"] < 40:
            h[3] = 0.06
            f[3] = np.random.default_rng(k).normal(0, 3.0)
        return h, f

    s, ests, scheds, states = closed_loop(1.6, modify=step_down)
    td = found["td"]
    late = [k for k in range(td, td + 40) if ests[k].late_touchdown[3]]
    n_grace = int(round(cfg.late_grace / DT))
    assert late and late[0] - td <= n_grace + 1
    assert all(ests[k].late_touchdown[3] for k in range(td + n_grace + 1, td + 40))
    assert np.all(states[td + n_grace + 1 : td + 40, 3] == ContactState.LATE_CONTACT)
    # when the ground is found, contact returns and the late flag clears
    assert not ests[td + 50].late_touchdown[3] and ests[td + 50].contact[3]
    assert states[td + 50, 3] == ContactState.STANCE
    assert not any(e.late_touchdown[:3].any() for e in ests)


def test_foot_on_the_ground_in_stance_keeps_contact_as_force_fades():
    det = ContactDetector()
    ones = np.ones(4, bool)
    est = det.update(
        ones, np.full(4, 0.5), np.full(4, 0.25), np.full(4, 0.25), np.zeros(4), np.full(4, 200.0)
    )
    assert est.contact.all()
    for _ in range(10):  # load fades to zero mid-stance, foot still on the ground
        est = det.update(ones, np.full(4, 0.6), np.full(4, 0.25), np.full(4, 0.25), np.zeros(4), np.zeros(4))
    assert est.contact.all() and not est.late_touchdown.any()
    # a swing foot skimming the ground with no force is not a contact
    for _ in range(10):
        est = det.update(~ones, np.full(4, 0.7), np.full(4, 0.25), np.full(4, 0.25), np.zeros(4), np.zeros(4))
    assert not est.contact.any() and not est.early_touchdown.any()


def test_single_sample_force_spike_is_rejected():
    det = ContactDetector()
    args = (np.zeros(4, bool), np.full(4, 0.7), np.full(4, 0.25), np.full(4, 0.25), np.full(4, 0.03))
    det.update(*args, np.zeros(4))
    est = det.update(*args, np.full(4, 400.0))  # one 1 ms spike
    assert not est.contact.any()
    est = det.update(*args, np.zeros(4))
    assert not est.contact.any()
    det.update(*args, np.full(4, 400.0))
    est = det.update(*args, np.full(4, 400.0))  # sustained: confirmed on the second tick
    assert est.contact.all() and est.early_touchdown.all()


def test_disabled_passes_the_schedule_through():
    det = ContactDetector(ContactDetectorConfig(enabled=False))
    sched = np.array([True, False, False, True])
    est = det.update(
        sched,
        np.full(4, 0.5),
        np.full(4, 0.25),
        np.full(4, 0.25),
        np.array([0.2, 0.0, 0.0, 0.2]),
        np.array([0.0, 300.0, 300.0, 0.0]),
    )
    assert np.array_equal(est.contact, sched)
    np.testing.assert_array_equal(est.probability, sched.astype(float))
    assert not est.early_touchdown.any() and not est.late_touchdown.any()
    assert isinstance(est, ContactEstimate) and est.force_probability[1] > 0.99


def test_estimate_is_fresh_arrays():
    det = ContactDetector()
    a = det.update(
        np.ones(4, bool), np.full(4, 0.5), np.full(4, 0.25), np.full(4, 0.25), np.zeros(4), np.full(4, 200.0)
    )
    p = a.probability.copy()
    det.update(
        np.zeros(4, bool), np.full(4, 0.5), np.full(4, 0.25), np.full(4, 0.25), np.full(4, 0.1), np.zeros(4)
    )
    np.testing.assert_array_equal(a.probability, p)


# --- force estimate ---------------------------------------------------------------------------


def _rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_foot_forces_invert_the_jacobian_transpose():
    rng = np.random.default_rng(7)
    kin = LegKinematics()
    q = nominal_joint_angles(height=0.45) + rng.normal(0, 0.1, 12)
    _, J = kin.forward(q)
    J = J.copy()
    R = _rotation(rng)
    F_world = rng.normal([0, 0, 150], 40, (4, 3))
    F_body = F_world @ R  # rows: Rᵀ F
    tau = np.concatenate([-J[i].T @ F_body[i] for i in range(4)])
    np.testing.assert_allclose(estimate_foot_forces(J, tau, R, damping=0.0), F_world, atol=1e-8)
    np.testing.assert_allclose(estimate_foot_forces(J, tau, R), F_world, rtol=5e-3, atol=0.5)
    bias = rng.normal(0, 2.0, 12)
    np.testing.assert_allclose(
        estimate_foot_forces(J, tau + bias, R, bias_torques=bias, damping=0.0), F_world, atol=1e-8
    )
    out = np.zeros((4, 3))
    assert estimate_foot_forces(J, tau, R, out=out) is out


def test_foot_forces_stay_bounded_at_a_singular_leg():
    kin = LegKinematics()
    _, J = kin.forward(np.zeros(12))  # straight legs: the knee Jacobian is singular
    J = J.copy()
    tau = np.tile([1.0, 5.0, 5.0], 4)
    F = estimate_foot_forces(J, tau, np.eye(3))
    assert np.all(np.isfinite(F)) and np.abs(F).max() < 1e4
    with pytest.raises(ValueError, match="jacobians"):
        estimate_foot_forces(J[:3], tau, np.eye(3))
    with pytest.raises(ValueError, match="torques"):
        estimate_foot_forces(J, np.full(12, np.nan), np.eye(3))
    with pytest.raises(ValueError, match="R_body"):
        estimate_foot_forces(J, tau, np.eye(2))


def test_the_compiled_tick_views_the_detector_state_where_the_detector_keeps_it():
    """``contact_views`` of the detector's ``kernel_state`` (three arrays) gives every
    field of its ``ContactDetectorState`` as the same memory in the same shape and dtype,
    and an update the detector makes shows through them (a wrong span would mix up ŝ and
    the touchdown flags)."""
    det = ContactDetector()
    views = contact_views(det.kernel_state)
    for name in ContactDetectorState._fields:
        mine, theirs = getattr(det.state, name), getattr(views, name)
        assert theirs.shape == mine.shape and theirs.dtype == mine.dtype, name
        assert theirs.ctypes.data == mine.ctypes.data, name
    bools = det.kernel_state[0]
    spans = [getattr(views, n) for n in ("initialised", "enabled", "shat", "touched", "prev_sched", "flags")]
    assert sum(v.size for v in spans) == bools.size
    assert len({v.ctypes.data for v in spans}) == len(spans)  # no two fields overlap
    assert views.enabled[0] and not ContactDetector(ContactDetectorConfig(enabled=False)).enabled
    est = det.update(
        np.ones(4, bool), np.full(4, 0.5), np.full(4, 0.25), np.full(4, 0.25), np.zeros(4), np.full(4, 150.0)
    )
    assert views.initialised[0]
    assert np.array_equal(views.fused[0], est.probability)
    assert np.array_equal(views.flags[0], est.contact)
