"""Tests for the event-based gait scheduler (paper Sec. III-A)."""

from __future__ import annotations

import numpy as np
import pytest

from cheetah3_gym.controllers.gait import (
    GAITS,
    ContactState,
    Gait,
    GaitScheduler,
    GaitSchedulerConfig,
    gait_views,
    get_gait,
    register_gait,
    unregister_gait,
)

DT = 0.001
MOVING = [name for name, g in GAITS.items() if not g.is_standing]


def run(s: GaitScheduler, seconds: float, estimate=None):
    """Step ``s``; return arrays of scheduled contact, control contact, state, θ."""
    n = int(round(seconds / s.dt))
    sched = np.zeros((n, 4), bool)
    ctrl = np.zeros((n, 4), bool)
    state = np.zeros((n, 4), int)
    theta = np.zeros(n)
    for k in range(n):
        s.step(estimate if not callable(estimate) else estimate(s, k))
        sched[k] = s.scheduled_contact
        ctrl[k] = s.control_contact
        state[k] = s.contact_state
        theta[k] = s.gait_phase
    return sched, ctrl, state, theta


def segments(sched_leg: np.ndarray, value: bool, dt: float) -> list[float]:
    """Durations (s) of complete runs of ``value`` (runs touching either end dropped)."""
    x = sched_leg.astype(int)
    edges = np.flatnonzero(np.diff(x)) + 1
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=False):
        if bool(x[a]) == value:
            out.append((b - a) * dt)
    return out


# --- gaits -----------------------------------------------------------------------------


def test_registry_has_the_reference_gaits_with_reference_numbers():
    for name in ("stand", "trot", "trot-run", "bound", "pace", "pronk", "gallop", "walk"):
        assert name in GAITS
    assert GAITS["trot"] == Gait("trot", 0.5, (0.5,) * 4, (0, 0.5, 0.5, 0))
    assert GAITS["gallop"].offsets == (0.0, 0.2, 0.7, 0.9)
    assert GAITS["walk"].period == 1.25 and GAITS["walk"].stance_fraction == (0.8,) * 4
    assert GAITS["stand"].is_standing and not GAITS["trot"].is_standing


def test_the_compiled_tick_views_the_gait_state_where_the_scheduler_keeps_it():
    """``gait_views`` of the scheduler's ``kernel_state`` gives every field of its
    ``GaitClockState`` as the same memory in the same shape and dtype, and a step the
    scheduler takes shows through them (a wrong span would mix up the clock's arrays)."""
    g = GaitScheduler("trot", dt=DT)
    views = gait_views(g.kernel_state)
    for name in type(g.state)._fields:
        mine, theirs = getattr(g.state, name), getattr(views, name)
        assert theirs.shape == mine.shape and theirs.dtype == mine.dtype, name
        assert theirs.ctypes.data == mine.ctypes.data, name
    for _ in range(120):
        g.step()
    assert np.array_equal(views.outputs[0], g.phase)
    assert np.array_equal(views.control, g.control_contact)


def test_unknown_gait_raises_naming_choices():
    with pytest.raises(ValueError, match=r"'canter'.*expected one of .*'trot'"):
        get_gait("canter")
    with pytest.raises(ValueError, match="canter"):
        GaitScheduler("canter")
    s = GaitScheduler("trot")
    with pytest.raises(ValueError, match="expected one of"):
        s.set_gait("skip")


def test_bad_gaits_and_arguments_raise():
    with pytest.raises(ValueError, match="period"):
        Gait("x", 0.0, (0.5,) * 4, (0,) * 4)
    with pytest.raises(ValueError, match="stance_fraction"):
        Gait("x", 0.5, (0.5, 0.5, 0.0, 0.5), (0,) * 4)
    with pytest.raises(ValueError, match="offsets"):
        Gait("x", 0.5, (0.5,) * 4, (0, 0, 1.0, 0))
    with pytest.raises(ValueError, match="offsets"):
        Gait("x", 0.5, (0.5,) * 4, (0, 0, np.nan, 0))
    with pytest.raises(ValueError, match="already registered"):
        register_gait(Gait("trot", 0.3, (0.5,) * 4, (0,) * 4))
    with pytest.raises(ValueError, match="dt"):
        GaitScheduler("trot", dt=-1.0)
    s = GaitScheduler("trot")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        s.step(np.ones(3, bool))
    with pytest.raises(ValueError, match="finite"):
        s.step(np.array([1.0, np.nan, 0.0, 1.0]))
    with pytest.raises(ValueError, match="transition_time"):
        s.set_gait("bound", transition_time=-1.0)
    with pytest.raises(ValueError, match="horizon"):
        s.contact_table(0, 0.03)
    with pytest.raises(ValueError, match="dt_mpc"):
        s.contact_table(10, float("nan"))
    with pytest.raises(ValueError, match="early_contact_min_phase"):
        GaitSchedulerConfig(early_contact_min_phase=1.5)


def test_register_custom_gait_and_run_it():
    g = register_gait(Gait("test-amble", 0.6, (0.6, 0.6, 0.6, 0.6), (0.0, 0.5, 0.25, 0.75)), overwrite=True)
    try:
        s = GaitScheduler("test-amble")
        sched, *_ = run(s, 3.0)
        np.testing.assert_allclose(sched[-1200:].mean(0), 0.6, atol=2e-3)
    finally:
        unregister_gait(g.name)
    assert "test-amble" not in GAITS


def test_gaits_are_registered_only_through_the_function():
    with pytest.raises(TypeError):
        GAITS["canter"] = GAITS["trot"]  # a read-only view
    with pytest.raises(ValueError, match="expected a Gait"):
        register_gait(("canter", 0.4, 0.5, (0, 0.5, 0.5, 0)))
    with pytest.raises(ValueError, match="'trot' is a built-in gait"):
        register_gait(Gait("trot", 0.3, (0.5,) * 4, (0,) * 4), overwrite=True)
    with pytest.raises(ValueError, match="'walk' is a built-in gait: it cannot be removed"):
        unregister_gait("walk")
    with pytest.raises(ValueError, match="'canter' is not registered"):
        unregister_gait("canter")
    with pytest.raises(ValueError, match="stance_fraction"):  # a bad table never reaches the registry
        register_gait(Gait("canter", 0.4, (0.5, 0.5, 1.5, 0.5), (0,) * 4))
    assert "canter" not in GAITS


# --- schedules ----------------------------------------------------------------------------


def test_trot_diagonal_pairs_in_phase_and_pairs_opposite():
    s = GaitScheduler("trot")
    sched, ctrl, state, _ = run(s, 3.0)
    steady = sched[600:]  # after every leg's first lift-off (≤ 0.5 s)
    assert np.array_equal(steady[:, 0], steady[:, 3])  # FR with HL
    assert np.array_equal(steady[:, 1], steady[:, 2])  # FL with HR
    assert np.all(steady[:, 0] != steady[:, 1])
    # without an estimate, control contact is the schedule and states are STANCE/SWING
    assert np.array_equal(ctrl, sched)
    assert set(np.unique(state)) == {ContactState.SWING, ContactState.STANCE}


def test_starts_on_four_feet():
    s = GaitScheduler("bound")
    assert s.scheduled_contact.all() and s.control_contact.all()


@pytest.mark.parametrize("name", MOVING)
def test_stance_fraction_and_period_match_the_gait(name):
    g = GAITS[name]
    s = GaitScheduler(name)
    sched, _, _, theta = run(s, 2.0 * g.period + 5.0 * g.period)
    n_period = int(round(g.period / DT))
    window = sched[-4 * n_period :]
    np.testing.assert_allclose(window.mean(0), g.stance_fraction, atol=1.5 * DT / g.period)
    for i in range(4):
        for d in segments(sched[:, i], True, DT)[1:]:  # skip the first (planted) stance
            assert d == pytest.approx(g.period * g.stance_fraction[i], abs=1.5 * DT)
        for d in segments(sched[:, i], False, DT):
            assert d == pytest.approx(g.period * (1 - g.stance_fraction[i]), abs=1.5 * DT)
    # each leg touches down when the gait clock passes its offset
    for i in range(4):
        td = np.flatnonzero(~sched[:-1, i] & sched[1:, i]) + 1
        assert len(td) >= 3
        err = (theta[td] - g.offsets[i] + 0.5) % 1.0 - 0.5
        assert np.all(np.abs(err) <= 1.5 * DT / g.period)


def test_phase_outputs_are_consistent():
    s = GaitScheduler("trot")
    run(s, 1.2)
    for _ in range(300):
        s.step(None)
        sc = s.scheduled_contact
        np.testing.assert_allclose(s.stance_phase, np.where(sc, s.phase, 0.0))
        np.testing.assert_allclose(s.swing_phase, np.where(sc, 0.0, s.phase))
        np.testing.assert_allclose(s.time_in_swing, np.where(sc, 0, s.phase * s.swing_duration), atol=1e-12)
        np.testing.assert_allclose(
            s.time_to_touchdown + s.time_in_swing, np.where(sc, 0, s.swing_duration), atol=1e-12
        )
        np.testing.assert_allclose(
            s.time_to_liftoff, np.where(sc, (1 - s.phase) * s.stance_duration, 0), atol=1e-12
        )
        np.testing.assert_allclose(s.stance_duration, 0.25, atol=1e-9)
        np.testing.assert_allclose(s.swing_duration, 0.25, atol=1e-9)
        assert np.all((s.phase >= 0) & (s.phase < 1))
    with pytest.raises(ValueError):
        s.phase[0] = 0.3  # read-only view


def test_stand_is_all_contact_forever():
    s = GaitScheduler("stand")
    sched, ctrl, state, _ = run(s, 2.0)
    assert sched.all() and ctrl.all() and np.all(state == ContactState.STANCE)
    assert np.all(s.phase == 0.5) and np.all(np.isinf(s.time_to_liftoff))
    assert np.all(np.isfinite(s.stance_duration))
    # a late estimate cannot lift a standing leg either; with no contact it is LATE
    s.reset("stand")
    sched, ctrl, state, _ = run(s, 0.1, estimate=np.array([True, True, True, False]))
    assert sched.all() and ctrl[-1].tolist() == [True, True, True, False]
    assert state[-1, 3] == ContactState.LATE_CONTACT


def test_stand_to_trot_to_stand():
    s = GaitScheduler("stand")
    run(s, 0.3)
    s.set_gait("trot")
    sched, *_ = run(s, 2.0)
    assert not sched[-500:].all()  # trotting
    assert np.array_equal(sched[-500:, 0], sched[-500:, 3])
    for i in range(4):
        for d in segments(sched[:, i], False, DT):
            assert d == pytest.approx(0.25, abs=1.5 * DT)
    s.set_gait("stand")
    sched, *_ = run(s, 1.0)
    assert sched[300:].all()  # each leg finished its swing (≤ 0.25 s) and stayed down
    for i in range(4):
        off = np.flatnonzero(~sched[:, i])
        if len(off):  # the last swing is a full one that ended on schedule
            assert off[-1] < 260


# --- MPC contact table ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,dt_mpc", [("trot", 0.033), ("gallop", 0.03), ("walk", 0.05), ("bound", 0.0335)]
)
def test_contact_table_matches_stepping_forward(name, dt_mpc):
    s = GaitScheduler(name)
    run(s, 0.737)
    horizon = 16
    table = s.contact_table(horizon, dt_mpc)
    assert table.shape == (horizon, 4) and table.dtype == bool
    # sample stepping forward at the same times (k · dt_mpc rounded to ticks)
    t0 = s.time
    got = [s.control_contact.copy()]
    k = 1
    while k < horizon:
        s.step(None)
        if abs(s.time - t0 - k * dt_mpc) < DT / 2:
            got.append(s.control_contact.copy())
            k += 1
    got = np.array(got)
    if dt_mpc / DT == round(dt_mpc / DT):
        assert np.array_equal(table, got)
    else:  # sample times fall between ticks: at most a tick's worth of disagreement
        assert (table != got).sum() <= 2


def test_contact_table_during_transition_matches_stepping_forward():
    s = GaitScheduler("trot")
    run(s, 1.0)
    s.set_gait("bound", transition_time=0.6)
    run(s, 0.2)
    table = s.contact_table(20, 0.033)
    got = []
    for _k in range(20):
        got.append(s.control_contact.copy())
        for _ in range(33):
            s.step(None)
    assert np.array_equal(table, np.array(got))


# --- contact events ------------------------------------------------------------------------


def _leg_in_swing_at_phase(s: GaitScheduler, leg: int, phase: float):
    while not (not s.scheduled_contact[leg] and s.swing_phase[leg] >= phase):
        s.step(None)


def test_early_touchdown_switches_to_contact_until_scheduled_liftoff():
    s = GaitScheduler("trot")
    ref = GaitScheduler("trot")
    run(s, 0.6)
    run(ref, 0.6)
    _leg_in_swing_at_phase(s, 0, 0.6)
    while ref.time < s.time - DT / 2:
        ref.step(None)
    contact = np.array(s.scheduled_contact)
    contact[0] = True  # FR hits the ground early
    states, ctrls, scheds = [], [], []
    lifted = False
    for _ in range(400):
        s.step(contact)
        ref.step(None)
        # the foot stays down until its scheduled lift-off, then follows the schedule
        lifted = lifted or (any(scheds) and not s.scheduled_contact[0])
        contact = np.array(ref.scheduled_contact)
        contact[0] = bool(ref.scheduled_contact[0]) if lifted else True
        states.append(int(s.contact_state[0]))
        ctrls.append(bool(s.control_contact[0]))
        scheds.append(bool(s.scheduled_contact[0]))
        assert np.array_equal(s.scheduled_contact, ref.scheduled_contact)  # schedule unchanged
    states, ctrls, scheds = map(np.array, (states, ctrls, scheds))
    assert states[0] == ContactState.EARLY_CONTACT and ctrls[0] and not scheds[0]
    first_stance = np.flatnonzero(scheds)[0]
    assert np.all(states[:first_stance] == ContactState.EARLY_CONTACT)
    assert np.all(ctrls[:first_stance])
    # the next swing starts on schedule: control contact ends exactly at scheduled lift-off
    liftoff = first_stance + np.flatnonzero(~scheds[first_stance:])[0]
    assert np.all(ctrls[first_stance:liftoff]) and not ctrls[liftoff]
    assert states[liftoff] == ContactState.SWING


def test_early_contact_in_first_half_of_swing_is_ignored():
    s = GaitScheduler("trot")
    run(s, 0.6)
    _leg_in_swing_at_phase(s, 1, 0.1)
    est = np.array(s.scheduled_contact)
    est[1] = True
    for _ in range(20):  # 20 ms: still before mid-swing
        s.step(est)
        assert s.contact_state[1] == ContactState.SWING and not s.control_contact[1]


def test_early_contact_stays_after_estimate_drops():
    s = GaitScheduler("trot")
    run(s, 0.6)
    _leg_in_swing_at_phase(s, 2, 0.7)
    est = np.array(s.scheduled_contact)
    est[2] = True
    s.step(est)
    assert s.contact_state[2] == ContactState.EARLY_CONTACT
    est[2] = False
    for _ in range(5):
        s.step(est)
    assert s.contact_state[2] == ContactState.EARLY_CONTACT and s.control_contact[2]


def test_late_touchdown_waits_for_contact_without_stalling_others():
    cfg = GaitSchedulerConfig()
    s = GaitScheduler("trot")
    ref = GaitScheduler("trot")
    run(s, 0.6)
    run(ref, 0.6)
    # step until FR is about to touch down
    while s.scheduled_contact[0] or s.time_to_touchdown[0] > 1.5 * DT:
        s.step(None)
        ref.step(None)
    found_at = 60  # the foot finds the ground 60 ms after the scheduled touchdown
    log = []
    for _k in range(400):
        est = np.array(s.scheduled_contact)
        if s.scheduled_contact[0]:
            est[0] = len([x for x in log if x[0]]) >= found_at
        s.step(est)
        ref.step(None)
        assert np.array_equal(s.scheduled_contact, ref.scheduled_contact)
        log.append((bool(s.scheduled_contact[0]), int(s.contact_state[0]), bool(s.control_contact[0])))
    sched = np.array([x[0] for x in log])
    state = np.array([x[1] for x in log])
    ctrl = np.array([x[2] for x in log])
    td = np.flatnonzero(sched)[0]
    n_grace = int(round(cfg.late_contact_grace / DT))
    # within the grace time the leg is still treated as stance
    assert np.all(state[td : td + n_grace - 1] == ContactState.STANCE)
    assert np.all(state[td + n_grace + 1 : td + found_at] == ContactState.LATE_CONTACT)
    assert not ctrl[td + n_grace + 1 : td + found_at].any()
    assert np.all(state[td + found_at + 1 : td + 240] == ContactState.STANCE)
    assert ctrl[td + found_at + 1 : td + 240].all()
    # other legs kept to the schedule (checked against the reference at every tick)


def test_missing_contact_for_a_whole_stance_then_swings_on_schedule():
    s = GaitScheduler("trot")
    ref = GaitScheduler("trot")
    run(s, 0.8)  # FR in swing (0.75 … 1.0 s)
    run(ref, 0.8)
    assert not s.scheduled_contact[0]
    never = lambda sc, k: np.array([False, *sc.scheduled_contact[1:]])  # noqa: E731
    sched, ctrl, state, _ = run(s, 1.0, estimate=never)
    sched_r, *_ = run(ref, 1.0)
    assert np.array_equal(sched, sched_r)
    leg = 0
    in_stance = sched[:, leg]
    # late in every stance after the grace time, swing in every swing
    assert np.all(state[~in_stance, leg] == ContactState.SWING)
    assert np.sum(state[in_stance, leg] == ContactState.LATE_CONTACT) >= in_stance.sum() - 50
    assert not ctrl[:, leg][state[:, leg] == ContactState.LATE_CONTACT].any()


def test_contact_table_predicts_a_late_leg_as_swing_until_its_liftoff():
    s = GaitScheduler("trot")
    run(s, 0.6)
    while not s.scheduled_contact[1] or s.stance_phase[1] < 0.2:
        est = np.array(s.scheduled_contact)
        est[1] = False
        s.step(est)
    assert s.contact_state[1] == ContactState.LATE_CONTACT
    table = s.contact_table(12, 0.033)
    remaining = s.time_to_liftoff[1]
    k_lo = int(np.ceil(remaining / 0.033))
    assert not table[:k_lo, 1].any()  # predicted without support for this stance
    nominal = GaitScheduler("trot")
    run(nominal, round(s.time / DT) * DT)
    ref = nominal.contact_table(12, 0.033)
    assert np.array_equal(table[:, [0, 2, 3]], ref[:, [0, 2, 3]])
    assert np.array_equal(table[k_lo + 1 :, 1], ref[k_lo + 1 :, 1])  # then nominal


# --- transitions --------------------------------------------------------------------------------


def test_trot_bound_trot_transitions_are_smooth_and_end_on_target_offsets():
    s = GaitScheduler("trot")
    run(s, 1.5)
    nominal_swing = min(GAITS["trot"].swing_durations + GAITS["bound"].swing_durations)
    sched_all = []
    for name in ("bound", "trot"):
        s.set_gait(name)  # default transition time
        sched, _, _, theta = run(s, 4.0)
        sched_all.append(sched)
        g = GAITS[name]
        assert not s.in_transition
        # end on the target gait: touchdowns at the gait clock's offsets, nominal lengths
        for i in range(4):
            td = np.flatnonzero(~sched[:-1, i] & sched[1:, i]) + 1
            late = td[td > len(sched) - 1000]
            err = (theta[late] - g.offsets[i] + 0.5) % 1.0 - 0.5
            assert np.all(np.abs(err) < 0.01), (name, i, err)
            assert segments(sched[:, i], False, DT)[-1] == pytest.approx(g.swing_durations[i], abs=1.5 * DT)
    sched = np.concatenate(sched_all)
    for i in range(4):
        swings = segments(sched[:, i], False, DT)
        stances = segments(sched[:, i], True, DT)
        assert min(swings) >= 0.6 * nominal_swing, (i, min(swings))
        assert min(stances) >= 0.6 * min(GAITS["bound"].stance_durations)


def test_instant_gait_switch_still_keeps_swings_long():
    s = GaitScheduler("trot")
    run(s, 1.3)
    s.set_gait("pace", transition_time=0.0)
    sched, *_ = run(s, 3.0)
    for i in range(4):
        swings = segments(sched[:, i], False, DT)
        assert min(swings) >= 0.7 * 0.175
    assert np.array_equal(sched[-500:, 0], sched[-500:, 2])  # right legs together
    assert np.array_equal(sched[-500:, 1], sched[-500:, 3])
    assert np.all(sched[-500:, 0] != sched[-500:, 1])


def test_set_same_gait_is_a_no_op_and_reset_restarts():
    s = GaitScheduler("trot")
    run(s, 0.7)
    before = (s.time, s.phase.copy())
    s.set_gait("trot")
    assert not s.in_transition and np.array_equal(s.phase, before[1])
    s.reset()
    assert s.time == 0.0 and s.scheduled_contact.all() and s.gait.name == "trot"


def test_random_gait_switches_keep_invariants_and_settle():
    rng = np.random.default_rng(11)
    s = GaitScheduler("trot")
    names = MOVING + ["stand"]
    logs = []
    for _ in range(12):
        s.set_gait(str(rng.choice(names)), transition_time=float(rng.choice([0.0, 0.3, 1.0])))
        sched, _, _, _ = run(s, float(rng.uniform(0.2, 1.2)))
        logs.append(sched)
        assert np.all((s.phase >= 0) & (s.phase <= 1)) and np.all(np.isfinite(s.stance_duration))
    s.set_gait("gallop")
    sched, _, _, theta = run(s, 4.0)
    logs.append(sched)
    sched_all = np.concatenate(logs)
    min_swing = min(min(GAITS[n].swing_durations) for n in MOVING)
    min_stance = min(min(GAITS[n].stance_durations) for n in MOVING)
    for i in range(4):
        assert min(segments(sched_all[:, i], False, DT)) >= 0.74 * min_swing
        assert min(segments(sched_all[:, i], True, DT)) >= 0.74 * min_stance
        td = np.flatnonzero(~sched[:-1, i] & sched[1:, i]) + 1
        err = (theta[td[td > 3000]] - GAITS["gallop"].offsets[i] + 0.5) % 1.0 - 0.5
        assert len(err) and np.all(np.abs(err) < 0.01)


def test_min_stance_legs_of_the_registered_gaits():
    got = {name: g.min_stance_legs for name, g in GAITS.items()}
    assert got == {
        "stand": 4,
        "trot": 2,
        "pace": 2,
        "walk": 3,
        "trot-run": 0,
        "bound": 0,
        "pronk": 0,
        "gallop": 0,
    }


def test_a_transition_that_would_leave_one_leg_down_gets_another_duration():
    """Trot → walk over the default 1 s, switched at this instant, schedules a moment with a
    single leg in stance; the scheduler picks a duration that keeps at least two."""
    s = GaitScheduler("trot")
    for _ in range(7000):
        s.step(None)
    tau = s.safe_transition_time("walk")
    assert tau != s.config.default_transition_time
    s.set_gait("walk", transition_time=tau)
    assert s.contact_table(800, 0.005).sum(axis=1).min() >= 2
    default = GaitScheduler("trot")
    for _ in range(7000):
        default.step(None)
    default.set_gait("walk")
    assert default.contact_table(800, 0.005).sum(axis=1).min() == 1  # what it avoids
    # Gaits with flight phases need no such care: the default stands.
    assert s.safe_transition_time("bound") == s.config.default_transition_time
