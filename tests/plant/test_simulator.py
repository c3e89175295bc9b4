"""The simulated hardware: tiers, actuators, sensors, power, randomisation, bad input."""

import math
import sys
import types

import numpy as np
import pytest

from cheetah3_gym.plant.params import Cheetah3Params, nominal_joint_angles
from cheetah3_gym.plant.records import LegCommand
from cheetah3_gym.plant.simulator import _NOISE_BLOCK, Randomization, SensorNoise, SimConfig, Simulator


@pytest.fixture(scope="module")
def sim():
    return Simulator()


def _stand_command(knees="forward"):
    return LegCommand.joint_pd(nominal_joint_angles(height=0.45, knees=knees), kp=400.0, kd=10.0)


@pytest.mark.parametrize("knees", ["forward", "backward"])
def test_joint_pd_stands_for_ten_seconds_without_drifting(sim, knees):
    sim.reset(seed=1, knees=knees)
    cmd = _stand_command(knees)
    for _ in range(1000):
        sim.step(cmd)
    start = sim.ground_truth()
    for _ in range(9000):
        sim.step(cmd)
    end = sim.ground_truth()
    assert not sim.diverged
    assert end.position[2] > 0.40
    assert np.linalg.norm(end.position[:2] - start.position[:2]) < 0.005
    assert abs(end.position[2] - start.position[2]) < 0.003
    assert np.abs(end.quaternion[1:]).max() < 0.01
    assert end.foot_contact.all()
    # Feet carry the weight: 45 kg · g split over the four feet.
    assert end.foot_forces_world[:, 2].sum() == pytest.approx(45 * 9.81, rel=0.02)
    assert sim.time == pytest.approx(10.0)


def test_ticks_alternate_four_and_five_physics_steps(sim):
    sim.reset(seed=0)
    cmd = _stand_command()
    counts = []
    for _ in range(10):
        before = sim.physics_steps
        sim.step(cmd)
        counts.append(sim.physics_steps - before)
    assert counts == [4, 5] * 5
    assert sim.data.time == pytest.approx(sim.time, abs=1 / 4500)


def test_same_seed_same_trajectory_bit_for_bit():
    """Also: a simulator built with ``reset=False`` (an env's, which resets before every
    episode) runs its first episode exactly as one whose constructor reset it, and refuses
    to step before that reset."""
    cfg = SimConfig(
        randomization=Randomization(friction=(0.5, 1.0), torque_gain=(0.9, 1.1), payload_mass=(0.0, 5.0))
    )
    a, b = Simulator(config=cfg), Simulator(config=cfg, reset=False)
    with pytest.raises(RuntimeError, match=r"Simulator\(reset=False\): call reset\(\) before step\(\)"):
        b.step(_stand_command())
    with pytest.raises(ValueError, match="reset = 'no': expected True or False"):
        Simulator(config=cfg, reset="no")
    out = []
    for s in (a, b):
        s.reset(seed=42)
        cmd = _stand_command()
        readings = [s.step(cmd).copy() for _ in range(300)]
        out.append(
            (
                np.concatenate([np.concatenate([r.gyro, r.accel, r.q, r.qd]) for r in readings]),
                s.data.qpos.copy(),
                s.energy_j,
            )
        )
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    assert out[0][2] == out[1][2]


def test_reset_restores_everything(sim):
    sim.reset(seed=7)
    cmd = _stand_command()
    first = [sim.step(cmd).copy() for _ in range(200)]
    push = _stand_command()
    push["tau_ff"] = 50.0
    for _ in range(100):
        sim.step(push)
    sim.reset(seed=7)
    second = [sim.step(cmd).copy() for _ in range(200)]
    for r1, r2 in zip(first, second, strict=False):
        np.testing.assert_array_equal(r1.accel, r2.accel)
        np.testing.assert_array_equal(r1.qd, r2.qd)
    assert sim.energy_j > 0


def test_different_seeds_give_different_noise(sim):
    sim.reset(seed=1)
    a = sim.step(_stand_command()).gyro.copy()
    sim.reset(seed=2)
    b = sim.step(_stand_command()).gyro.copy()
    assert not np.array_equal(a, b)


def test_sensors_are_noisy_but_honest():
    sim = Simulator()
    sim.reset(seed=3)
    cmd = _stand_command()
    for _ in range(500):
        sim.step(cmd)
    acc, gyro = [], []
    for _ in range(500):
        r = sim.step(cmd)
        acc.append(r.accel.copy())
        gyro.append(r.gyro - sim.data.qvel[3:6])
    acc, gyro = np.array(acc), np.array(gyro)
    # Standing: the accelerometer reads +g along body z; gyro error = bias + white noise.
    assert acc.mean(0)[2] == pytest.approx(9.81, abs=0.1)
    assert np.abs(gyro.mean(0)).max() < 0.01
    assert 0.003 < gyro.std(0).mean() < 0.008  # the configured 0.005 rad/s
    # Encoders are quantised and match the truth to the resolution.
    truth = sim.ground_truth().q
    res = 2 * math.pi / (16384 * Cheetah3Params().joint_gear_ratios.mean())
    assert np.abs(r.q - truth).max() <= res
    quiet = Simulator(config=SimConfig(sensor_noise=False))
    quiet.reset(seed=3)
    r = quiet.reset(seed=3)
    # No quantisation when quiet: the reading lags the truth by one 4.5 kHz step only.
    np.testing.assert_allclose(r.q, quiet.ground_truth().q, atol=1e-5)
    assert not np.array_equal(r.q / res, np.round(r.q / res))


def test_current_loop_lags_the_command():
    """First-order 400 Hz lag: after one time constant the torque reaches 63 %."""
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0)
    cmd = LegCommand(tau_ff=[0.0, 0.0, 0.0] * 4)
    cmd["tau_ff"] = np.tile([0.0, 0.0, 100.0], 4)
    tau_c = 1 / (2 * math.pi * 400)
    sim.step(cmd)  # 4 physics steps = 0.889 ms = 2.2 time constants
    expected = 100 * (1 - math.exp(-4 / 4500 / tau_c))
    assert sim.data.act[2] == pytest.approx(expected, rel=0.05)
    assert sim.reading.tau[2] == pytest.approx(expected, rel=0.05)


def test_torque_speed_envelope():
    """No motoring torque past the max joint speed; full torque up to the corner speed."""
    sim = Simulator(config=SimConfig(sensor_noise=False))
    p = sim.params
    sim.reset(seed=0)
    d = sim.data
    from cheetah3_gym.plant.actuators import leg_kernel

    cmd = LegCommand(tau_ff=np.tile([200.0, 200.0, 200.0], 4)).data
    for speed, expect in ((0.0, 200.0), (5.0, 200.0), (21.0, 0.0), (-21.0, 200.0), (0.75 * 21, 230 * 0.5)):
        d.qvel[6:18] = speed
        ctrl = np.zeros(12)
        state = (sim._enc_state.copy(), np.zeros(12), np.zeros(12), ctrl, np.zeros(2))
        leg_kernel(d.qpos, d.qvel, d.actuator_force, cmd, sim._leg_constants, state)
        assert ctrl[0] == pytest.approx(expect, abs=1e-9), speed
    assert p.corner_speed_fraction == 0.5


def test_energy_integrates_power():
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0)
    cmd = _stand_command()
    powers = []
    for _ in range(1000):
        sim.step(cmd)
        powers.append(sim.power_w)
    assert sim.energy_j == pytest.approx(np.mean(powers) * 1.0, rel=0.05)
    # Standing in a crouch costs copper loss: i_q = τ / (1.5 Kt N), P = 1.5 R i_q² per motor.
    tau = sim.ground_truth().tau
    gears = np.tile(sim.params.joint_gear_ratios, 4)
    p = sim.params
    copper = np.sum(1.5 * p.motor_resistance * (tau / (1.5 * p.motor_kt * gears)) ** 2)
    assert sim.power_w == pytest.approx(copper, rel=0.1)


def test_power_convention_at_a_hand_computed_operating_point():
    """The MIT actuator model's convention (params.motor_kt): a knee holding 29 N·m at rest
    and a hip driving 10 N·m at 2 rad/s, worked by hand:

    knee: N = 7.67 · 1.15 = 8.8205, τ_m = 3.2878 N·m, i_q = τ_m / (1.5 · 0.266) = 8.2401 A,
          P = 1.5 · 0.45 · i_q² = 45.832 W;
    hip:  τ_m = 10 / 7.67 = 1.30378 N·m, i_q = 3.26762 A, P = 7.2073 W + 10 · 2 = 27.2073 W.
    """
    from cheetah3_gym.plant.actuators import bus_power, motor_power_terms

    p = Cheetah3Params()
    tau = np.zeros(12)
    w = np.zeros(12)
    tau[2], tau[4], w[4] = 29.0, 10.0, 2.0  # FR knee, FL hip
    total = bus_power(tau, w, p.joint_gear_ratios, p.motor_torque_per_amp, p.motor_loss_resistance)
    assert total == pytest.approx(45.832 + 27.2073, abs=2e-3)
    copper, mech = motor_power_terms(p, tau, w)
    assert copper[2] == pytest.approx(45.832, abs=1e-3) and copper[4] == pytest.approx(7.2073, abs=1e-3)
    assert mech[4] == 20.0 and mech[2] == 0.0
    # The simulator's kernel integrates exactly this power (the constants come from params).
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0)
    d = sim.data
    from cheetah3_gym.plant.actuators import leg_kernel

    energy = np.zeros(2)
    qvel = d.qvel.copy()
    qvel[6:18] = w
    state = (sim._enc_state.copy(), np.zeros(12), np.zeros(12), np.zeros(12), energy)
    leg_kernel(d.qpos, qvel, tau, LegCommand().data, sim._leg_constants, state)
    assert energy[1] == pytest.approx(total, rel=1e-12)
    assert energy[0] == pytest.approx(total * sim.physics_dt, rel=1e-12)
    # A braking motor feeds the bus, but nothing is charged back into the battery.
    w[4] = -50.0
    assert bus_power(tau, w, p.joint_gear_ratios, p.motor_torque_per_amp, p.motor_loss_resistance) == 0.0


def test_power_convention_constants_are_documented_in_params():
    p = Cheetah3Params()
    assert p.motor_torque_per_amp == pytest.approx(0.399)
    assert p.motor_loss_resistance == pytest.approx(0.675)
    # Stall at the Table II torque fits the bus's sinusoidal voltage limit in this convention.
    i_q = p.actuator_max_torque / p.gear_ratio / p.motor_torque_per_amp
    assert p.motor_resistance * i_q < p.battery_voltage / math.sqrt(3)
    with pytest.raises(ValueError, match="copper_loss_factor = -1"):
        Cheetah3Params(copper_loss_factor=-1.0)


def test_cartesian_pd_holds_a_foot_target():
    """Eq. 8: with the robot hanging in the air, Cartesian PD puts the foot where asked."""
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0, drop=1.0)
    sim.model.opt.gravity[:] = 0.0
    target = sim.params.hip_positions + [0.05, 0.0, -0.40]
    target[:, 1] += np.array([-1, 1, -1, 1]) * sim.params.abad_offset
    cmd = LegCommand(p_des=target, kp_cart=[2000.0, 2000.0, 2000.0], kd_cart=[40.0, 40.0, 40.0])
    for _ in range(500):
        sim.step(cmd)
    from cheetah3_gym.plant.kinematics import LegKinematics

    p, _ = LegKinematics().forward(sim.ground_truth().q)
    np.testing.assert_allclose(p, target, atol=5e-3)
    sim.model.opt.gravity[:] = [0, 0, -9.81]


def test_bad_commands_raise_clear_errors(sim):
    sim.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        LegCommand(q_des=[float("nan")] * 12)
    with pytest.raises(ValueError, match="shape"):
        LegCommand(q_des=np.zeros(5))
    with pytest.raises(KeyError, match="unknown LegCommand fields \\['torque'\\]"):
        LegCommand.from_dict({"torque": np.zeros(12)})
    cmd = LegCommand()
    cmd.data[5, 0, 0] = np.inf
    with pytest.raises(ValueError, match="q_des"):
        sim.step(cmd)
    with pytest.raises(TypeError, match="LegCommand"):
        sim.step(np.zeros(12))


def test_rates_and_configs_are_validated():
    with pytest.raises(ValueError, match="ratio"):
        SimConfig(physics_rate=1000.0 * math.pi)
    with pytest.raises(ValueError, match="ratio"):
        SimConfig(physics_rate=500.0, control_rate=1000.0)
    with pytest.raises(ValueError, match="link_delay"):
        SimConfig(link_delay=3)
    with pytest.raises(ValueError, match="gyro_std"):
        SensorNoise(gyro_std=-1.0)
    with pytest.raises(ValueError, match="friction"):
        Randomization(friction=(1.0, 0.5))
    s = Simulator(config=SimConfig(physics_rate=2000.0, control_rate=1000.0))
    s.reset(seed=0)
    s.step(_stand_command())
    assert s.physics_steps == 2
    with pytest.raises(ValueError, match="seed"):
        s.reset(seed=-3)


def test_link_delay_holds_the_command_one_tick():
    sims = [Simulator(config=SimConfig(link_delay=k, sensor_noise=False)) for k in (0, 1)]
    cmd = LegCommand(tau_ff=np.tile([0.0, 0.0, 50.0], 4))
    before = []
    for s in sims:
        s.reset(seed=0, settle=0.0)
        before.append(s.data.act[2])
        s.step(cmd)
    assert sims[0].data.act[2] - before[0] > 10.0
    assert sims[1].data.act[2] == before[1] == 0.0  # the delayed link still holds zero torque


def test_randomisation_draws_from_the_seed():
    cfg = SimConfig(
        randomization=Randomization(
            friction=(0.4, 1.2),
            payload_mass=(1.0, 10.0),
            torque_gain=(0.9, 1.1),
            noise_scale=(0.5, 2.0),
            link_delay=(0, 1),
        )
    )
    s = Simulator(config=cfg)
    s.reset(seed=5)
    draw = (s.friction, s.payload_mass, s.torque_gain.copy(), s.noise_scale)
    assert 0.4 <= s.friction <= 1.2 and 1.0 <= s.payload_mass <= 10.0
    assert np.all((0.9 <= s.torque_gain) & (s.torque_gain <= 1.1))
    assert sum(s.model.body_mass) == pytest.approx(45.0 + s.payload_mass)
    s.reset(seed=6)
    assert s.friction != draw[0]
    s.reset(seed=5)
    assert (s.friction, s.payload_mass, s.noise_scale) == (draw[0], draw[1], draw[3])
    # Off by default: the nominal robot.
    plain = Simulator()
    plain.reset(seed=5)
    assert plain.friction == 0.8 and plain.payload_mass == 0.0 and plain.link_delay == 0


def test_divergence_is_reported_not_continued():
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0)
    sim.data.qvel[6:] = 1e12
    sim.step(_stand_command())
    assert sim.diverged and sim.divergence_count == 1
    r = sim.step(_stand_command())  # does not raise, returns the last reading
    assert r is sim.reading
    sim.reset(seed=0)
    assert not sim.diverged


def test_the_compiled_leg_loop_steps_exactly_as_the_python_loop():
    """The tick's leg loop in one compiled call (mj_step through MuJoCo's C API) gives the
    same state and readings, bit for bit, as stepping from Python, past the first block of
    sensor noise (the compiled tick then reads the next block by its new address); so does
    the reset's 0.6 s settle, one compiled call of 2,700 physics steps."""
    from cheetah3_gym.plant.mjc import MJ_STEP
    from cheetah3_gym.plant.records import LegCommand

    if not MJ_STEP:
        pytest.skip("mj_step's address is not available on this platform")
    runs = []
    for compiled in (True, False):
        sim = Simulator(compiled_loop=compiled)
        assert sim.compiled_loop is compiled
        r = sim.reset(seed=3)
        settled = np.concatenate([sim.data.qpos, sim.data.qvel, r.gyro, r.accel, r.q, r.qd, r.tau])
        q0 = sim.data.qpos[7:19].copy()
        readings = []
        for k in range(_NOISE_BLOCK + 100):
            q = q0 + 0.2 * np.sin(0.02 * k + np.arange(12))
            r = sim.step(LegCommand.joint_pd(q, kp=300.0, kd=8.0))
            readings.append(np.concatenate([r.gyro, r.accel, r.q, r.qd, r.tau]))
        runs.append((sim.data.qpos.copy(), sim.data.qvel.copy(), np.array(readings), sim.energy_j, settled))
    (qa, va, ra, ea, sa), (qb, vb, rb, eb, sb) = runs
    assert np.array_equal(sa, sb)  # the settled start
    assert np.array_equal(qa, qb) and np.array_equal(va, vb) and np.array_equal(ra, rb) and ea == eb
    assert np.abs(qa[7:19] - q0).max() > 0.05  # the legs moved


def test_cold_kernels_names_what_is_not_cached(monkeypatch, capsys):
    """Once the tick has run, every kernel is in numba's cache (nothing to say before a
    run); a kernel without a cache entry is named, and a run then says it is compiling."""
    import numba

    import cheetah3_gym.app.compile_cache as cc
    from cheetah3_gym.app.runner import RunSpec, make_env, warm_up

    env = make_env(RunSpec(duration=0.1))
    env.reset(seed=0)
    env.step(None)
    assert cc.cold_kernels() == []
    assert warm_up(env, 0) is False

    @numba.njit(cache=False)
    def uncached(x):
        return x + 1

    monkeypatch.setattr(cc, "KERNELS", cc.KERNELS + (("test_simulator_module", "uncached"),))
    monkeypatch.setitem(sys.modules, "test_simulator_module", types.SimpleNamespace(uncached=uncached))
    assert cc.cold_kernels() == ["test_simulator_module.uncached"]
    assert warm_up(env, 0) is True
    assert "compiling the numba kernels" in capsys.readouterr().err
