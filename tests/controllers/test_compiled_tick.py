"""The controller tick's compiled stages give the same numbers, to the bit, as the checked
Python forms they replace (``reference_sense.py``: stages 2-4 one component call at a
time); odd readings are converted or refused at the boundary."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_sense import reference_sense  # tests/controllers/reference_sense.py

from cheetah3_gym.controllers import locomotion
from cheetah3_gym.controllers.command import CommandFilter
from cheetah3_gym.controllers.interface import StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController, _round3_interval
from cheetah3_gym.controllers.support_polygon import (
    SupportPolygon,
    SupportPolygonConfig,
    predictive_support_polygon,
)
from cheetah3_gym.plant.records import SensorReading
from cheetah3_gym.plant.simulator import SimConfig, Simulator


def _run(controller: str, compiled: bool, ticks: int, seed: int = 4, estimator: str = "kalman"):
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller=controller, gait="trot", estimator=estimator))
    if not compiled:  # every tick through the reference: stages 2-4 one call at a time
        ctrl._sense = lambda reading, *_: reference_sense(ctrl, reading)
    reading = sim.reset(seed=seed)
    ctrl.reset(reading)
    log = []
    for t in range(ticks):
        gait = "pace" if t >= ticks // 2 else None
        truth = sim.ground_truth() if estimator == "ground-truth" else None
        out = ctrl.step(reading, StackCommand(0.8, 0.1, 0.4, gait=gait), truth=truth)
        e = out.estimate
        log.append(
            np.concatenate(
                [
                    e.position,
                    e.velocity,
                    e.rotation.ravel(),
                    e.foot_positions.ravel(),
                    out.contact_probability,
                    out.gait_phase,
                    out.planned_forces.ravel(),
                    out.command.data.ravel(),
                ]
            )
        )
        reading = sim.step(out.command)
    d = ctrl.diagnostics
    counts = (d.early_touchdowns, d.late_touchdowns, d.steps_detected, d.estimator_resets)
    return np.array(log), counts


def _mpc_trot(seed, config=None):
    """A simulator (``config``: a ``SimConfig``) reset with ``seed`` and the blind MPC trot
    controller reset on its reading."""
    sim = Simulator() if config is None else Simulator(config=config)
    reading = sim.reset(seed=seed)
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    ctrl.reset(reading)
    return sim, ctrl, reading


@pytest.mark.parametrize("controller", ["mpc", "qp"])
def test_compiled_sensing_equals_the_reference_bit_for_bit(controller):
    """Stages 2-4 (kinematics, estimator, foot forces, contact fusion, gait clock, contact
    events) in one compiled call against the same stages called one by one, through a
    trot and a switch to the pace."""
    fast, fast_counts = _run(controller, True, 1200)
    slow, slow_counts = _run(controller, False, 1200)
    assert fast_counts == slow_counts
    assert np.array_equal(fast, slow)


def test_compiled_sensing_with_the_ground_truth_estimator_equals_the_reference():
    """The ground-truth estimator behind the same compiled tick (read between its sensing
    and contact calls) against the reference stages."""
    fast, fast_counts = _run("mpc", True, 300, estimator="ground-truth")
    slow, slow_counts = _run("mpc", False, 300, estimator="ground-truth")
    assert fast_counts == slow_counts
    assert np.array_equal(fast, slow)


def test_a_reading_of_lists_is_converted_at_the_boundary_and_gives_the_same_command():
    sim = Simulator(config=SimConfig(sensor_noise=False))
    reading = sim.reset(seed=0)
    a = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    b = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    a.reset(reading)
    b.reset(reading)
    for _ in range(30):
        out_a = a.step(reading, StackCommand(0.5))
        as_lists = SensorReading(
            reading.time,
            reading.gyro.tolist(),
            reading.accel.tolist(),
            reading.q.tolist(),
            reading.qd.tolist(),
            reading.tau.tolist(),
        )
        out_b = b.step(as_lists, StackCommand(0.5))
        assert np.array_equal(out_a.command.data, out_b.command.data)
        reading = sim.step(out_a.command)


def test_a_non_finite_reading_still_raises_the_estimators_error():
    sim, ctrl, reading = _mpc_trot(0, SimConfig(sensor_noise=False))
    for _ in range(5):
        reading = sim.step(ctrl.step(reading, StackCommand(0.0)).command)
    bad = reading.copy()
    bad.gyro[1] = math.nan
    with pytest.raises(ValueError, match="gyro"):
        ctrl.step(bad, StackCommand(0.0))


def test_non_finite_torques_still_raise_the_foot_force_error_from_the_one_call_tick():
    """The common tick's single compiled call (sensing and contact) stops at bad torques
    and the checked foot-force function names them."""
    sim, ctrl, reading = _mpc_trot(0, SimConfig(sensor_noise=False))
    for _ in range(5):
        reading = sim.step(ctrl.step(reading, StackCommand(0.0)).command)
    bad = reading.copy()
    bad.tau[4] = math.inf
    with pytest.raises(ValueError, match=r"(?s)torques = .*: expected finite \(12,\) joint torques"):
        ctrl.step(bad, StackCommand(0.0))


def test_an_estimate_kept_by_a_caller_is_not_changed_by_later_ticks():
    """Each tick's estimate (one fresh record, its fields views into it), reference,
    contact estimate and contact probability are the caller's: later ticks write new
    arrays, never the ones handed out."""
    sim, ctrl, reading = _mpc_trot(seed=1)
    kept = []
    for _ in range(40):
        out = ctrl.step(reading, StackCommand(0.8, 0.0, 0.3))
        e, ref, ce = out.estimate, ctrl.reference, ctrl.contact_estimate
        arrays = (
            *vars(e).values(),
            ref.velocity_body,
            ref.velocity_world,
            ref.position_xy,
            ref.command,
            *ce,
            out.contact_probability,
        )
        kept.append((arrays, [a.copy() for a in arrays]))
        reading = sim.step(out.command)
    for arrays, values in kept:
        for a, v in zip(arrays, values, strict=True):
            assert np.array_equal(a, v)
    first, last = kept[0][0], kept[-1][0]
    assert not any(np.shares_memory(a, b) for a in first for b in last)


def test_a_reading_of_the_wrong_shape_is_refused_at_the_boundary_naming_the_field():
    sim, ctrl, reading = _mpc_trot(0, SimConfig(sensor_noise=False))
    bad = reading.copy()
    bad.q = bad.q[:9]
    with pytest.raises(ValueError, match=r"(?s)reading.q = .*: expected 12 joint values"):
        ctrl.step(bad, StackCommand(0.0))
    bad = reading.copy()
    bad.tau = "torques"
    with pytest.raises(ValueError, match=r"reading.tau = 'torques': expected 12 joint torques"):
        ctrl.step(bad, StackCommand(0.0))


_xy = st.floats(-2.0, 2.0, allow_nan=False)
_phase = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    feet=st.lists(st.tuples(_xy, _xy, _xy), min_size=4, max_size=4),
    phase=st.lists(_phase, min_size=4, max_size=4),
    contact=st.lists(st.booleans(), min_size=4, max_size=4),
    sigma=st.floats(0.05, 0.4),
)
def test_the_compiled_support_polygon_equals_eq_10_to_15_in_python(feet, phase, contact, sigma):
    cfg = SupportPolygonConfig(sigma, sigma * 0.9, sigma * 1.1, sigma)
    fw = np.array(feet, dtype=float)
    ph = np.array(phase)
    sc = np.array(contact, dtype=bool)
    com, verts = predictive_support_polygon(fw[:, :2], ph, sc, cfg)
    poly = SupportPolygon(cfg)
    assert np.array_equal(poly.update(fw, ph, sc), com)
    assert np.array_equal(poly.vertices, verts)


def test_the_trusted_command_filter_update_equals_the_checked_one():
    a, b = CommandFilter(), CommandFilter()
    rng = np.random.default_rng(1)
    p = np.array([0.3, -0.2, 0.5])
    for k in range(400):
        cmd = (float(rng.uniform(-1, 3)), float(rng.uniform(-1, 1)), float(rng.uniform(-3, 3)))
        yaw = float(0.01 * k + 0.05 * rng.standard_normal())
        p = p + 0.001 * rng.standard_normal(3)
        ra = a.update(*cmd, 0.001, yaw, p)
        rb = b.update_trusted(*cmd, 0.001, yaw, p)
        for x, y in zip(ra, rb, strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    assert np.array_equal(a.trajectory(10, 0.03, 0.5), b.trajectory(10, 0.03, 0.5))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    yaw=st.one_of(
        st.floats(-7.0, 7.0, allow_nan=False),
        st.integers(-7000, 7000).map(lambda k: k / 1000.0 + 0.0005),  # on a rounding boundary
    ),
    t=st.floats(0.0, 1.0),
)
def test_the_posture_keys_yaw_interval_rounds_alike(yaw, t):
    """Every yaw in the interval that ``_tick`` skips the key for rounds as ``yaw`` does."""
    r = round(yaw, 3)
    lo, hi = _round3_interval(r, yaw)
    assert lo <= yaw <= hi
    assert round(lo, 3) == r and round(hi, 3) == r
    assert round(lo + t * (hi - lo), 3) == r
    assert hi - lo > 0.0009  # wide enough to skip most ticks


def test_the_posture_keys_fast_path_gives_the_same_commands(monkeypatch):
    """Skipping the posture key inside the yaw interval changes nothing: a turning trot
    (ψ_d crossing many 1 mrad steps) against one that rounds every tick."""

    def run():
        sim, ctrl, reading = _mpc_trot(seed=2)
        log = []
        for _ in range(400):
            out = ctrl.step(reading, StackCommand(0.6, 0.0, 0.8))
            log.append(out.command.data.copy())
            reading = sim.step(out.command)
        return np.array(log)

    fast = run()
    monkeypatch.setattr(locomotion, "_round3_interval", lambda r, yaw: (yaw, yaw))
    assert np.array_equal(fast, run())


def test_the_contact_estimate_is_none_before_the_first_tick_and_fresh_after():
    sim, ctrl, reading = _mpc_trot(seed=1)
    assert ctrl.contact_estimate is None and ctrl.reference is None
    out = ctrl.step(reading, StackCommand(0.5))
    ce = ctrl.contact_estimate
    assert np.array_equal(ce.probability, out.contact_probability)
    assert not np.shares_memory(ce.probability, out.contact_probability)
    assert ctrl.reference.yaw == ctrl.command_filter.yaw
    ctrl.reset(reading)
    assert ctrl.contact_estimate is None and ctrl.reference is None


def test_the_compiled_tick_views_the_sensing_buffers_where_the_controller_keeps_them():
    """``sense_views`` of the controller's flat sensing buffers gives every field of
    ``SENSE_LAYOUT`` in its place (the same memory as the controller's named arrays, no
    two overlapping), ``touchdown`` shared by both views and ``prev_swing`` the swing
    state's; a reset gives fresh buffers, zero but for the footholds under the feet (a
    wrong span would have the estimator read the contact stage's arrays)."""
    from cheetah3_gym.controllers.locomotion_kernels import SENSE_LAYOUT, sense_views

    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    reading = sim.reset(seed=1)
    ctrl.reset(reading)
    for _ in range(30):
        reading = sim.step(ctrl.step(reading, StackCommand(0.5)).command)
    floats, bools, prev_swing = ctrl._buffers
    inputs, sense = sense_views(ctrl._buffers)
    names = {f: v for views in (inputs, sense) for f, v in zip(type(views)._fields, views, strict=True)}
    for fields, flat in zip(SENSE_LAYOUT, (floats, bools), strict=True):
        at = 0
        for name, shape in fields:
            got = names[name]
            assert got.shape == shape and got.dtype == flat.dtype, name
            assert got.ctypes.data == flat.ctypes.data + at * flat.itemsize, name
            at += int(np.prod(shape))
        assert at == flat.size
    assert inputs.touchdown.ctypes.data == sense.touchdown.ctypes.data
    assert sense.prev_swing.ctypes.data == prev_swing.ctypes.data
    for mine, view in (
        (ctrl._p_rel, inputs.p_rel),
        (ctrl._jac, inputs.jac),
        (ctrl._trust, inputs.trust),
        (ctrl._p_contact, inputs.p_contact),
        (ctrl._v_contact, inputs.v_contact),
        (ctrl._h_buf, inputs.height),
        (ctrl._ht_buf, inputs.height_trust),
        (ctrl.touchdown_positions, inputs.touchdown),
        (ctrl._foot_world, sense.foot_world),
        (ctrl._grf, sense.grf),
        (ctrl._planted_prev, sense.planted_prev),
        (ctrl._liftoff, sense.liftoff),
    ):
        assert mine.ctypes.data == view.ctypes.data
    assert np.abs(ctrl._jac).max() > 0.0 and np.abs(ctrl._grf).max() > 0.0
    old = floats
    ctrl.reset(reading)  # fresh buffers: zero but for the footholds where the feet stand
    inputs, sense = sense_views(ctrl._buffers)
    assert ctrl._buffers[0] is not old and not ctrl._buffers[1].any()
    assert np.count_nonzero(ctrl._buffers[0]) == np.count_nonzero(inputs.touchdown) > 0
    assert not inputs.touchdown[:, 2].any()


class _PythonMPCTick(LocomotionController):
    """The controller with its MPC ticks between solves in Python (``_mpc_forces`` and
    ``tick_commands_kernel``), never through ``_mpc_walk_kernel`` or ``_mpc_tick_kernel``:
    the reference."""

    def _mpc_walks(self) -> bool:
        return False


#: The careful stair mode on flat ground: every touchdown 2 mm off the plane reads as a
#: step, and the mode's speed cap applies on any slope.
_CAREFUL = {"step_detect_height": 0.002, "rough_speed_slope": 0.0}


def _pushed_trot(cls, ticks=1500, speed=0.8, **options):
    """An MPC trot turning at ``speed`` m/s with a residual and the walking push recovery
    on, pushed sideways at 0.6 s (300 N for 0.2 s) and switched to the pace at 1.0 s: per
    tick the estimate, forces, leg commands, reference and posture, and the diagnostics'
    counts."""
    sim = Simulator()
    config = LocomotionConfig(controller="mpc", gait="trot", walking_push_speed=0.3, **options)
    ctrl = cls(config)
    reading = sim.reset(seed=3)
    ctrl.reset(reading)
    residual = locomotion.Residual(
        forces=np.full((4, 3), 2.0), footholds=np.full((4, 2), 0.01), apex=np.full(4, 0.01)
    )
    log = []
    for t in range(ticks):
        sim.data.xfrc_applied[sim.trunk_id, 1] = 300.0 if 600 <= t < 800 else 0.0
        command = StackCommand(speed, 0.0, 0.3, gait="pace" if t >= 1000 else None)
        out = ctrl.step(reading, command, residual if t >= 200 else None)
        ref = ctrl.reference
        log.append(
            np.concatenate(
                [
                    out.estimate.position,
                    out.planned_forces.ravel(),
                    out.command.data.ravel(),
                    ref.velocity_world,
                    ref.position_xy,
                    ctrl.plane,
                    [ref.yaw, ref.yaw_rate, *ctrl.posture_des],
                ]
            )
        )
        reading = sim.step(out.command)
    d = ctrl.diagnostics
    counts = (
        d.mpc_solves,
        d.plan_reuses,
        d.qp_fallbacks,
        d.push_recoveries,
        d.steps_detected,
        d.force_source,
    )
    return np.array(log), counts


@pytest.mark.parametrize("speed, options", [(0.8, {}), (0.5, _CAREFUL)], ids=["trot", "careful"])
def test_the_compiled_mpc_walking_tick_equals_the_python_steps(monkeypatch, speed, options):
    """``_mpc_walk_kernel`` (stages 2-4, the plane refit, the careful stair mode, the
    command filter, the plan's row and the leg stage in one call) gives the Python steps'
    numbers to the bit, through a residual, a walking push that the reference goes with, a
    gait switch, and (``careful``) the stair mode's steps and speed cap; and it is the
    path most ticks take to their end."""
    stages = []
    kernel = locomotion._mpc_walk_kernel

    def counted(*args):
        result = kernel(*args)
        stages.append(result[1])
        return result

    monkeypatch.setattr(locomotion, "_mpc_walk_kernel", counted)
    fast, fast_counts = _pushed_trot(LocomotionController, speed=speed, **options)
    slow, slow_counts = _pushed_trot(_PythonMPCTick, speed=speed, **options)
    assert stages.count(2) > 1300  # the ticks that re-plan stop at stage 1
    assert fast_counts == slow_counts
    assert fast_counts[3] >= 1  # the push was gone with
    if options:
        assert fast_counts[4] >= 1  # the careful stair mode was on
    assert np.array_equal(fast, slow)
