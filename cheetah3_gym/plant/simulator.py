"""The multi-rate Cheetah 3 simulator (paper Sec. II-C).

Tiers:

* physics and the leg-level controllers at 4.5 kHz (``SimConfig.physics_rate``): each
  physics step runs the leg kernel (encoders, velocity filter, eq. 8 / joint PD,
  torque–speed envelope, electrical power) and one ``mj_step``; the current loop's 400 Hz
  lag and gear friction are in the MuJoCo model;
* the locomotion tick at 1 kHz (``SimConfig.control_rate``): ``Simulator.step(command)``
  takes one ``LegCommand`` (zero-order held by the leg controllers until the next tick,
  optionally delayed by one tick on the 1 kHz link) and returns the ``SensorReading``
  at the end of the tick.

4500 / 1000 is not an integer: tick k ends at physics step ⌊k · 4.5⌋, so ticks alternate
between 4 and 5 physics steps, as two free-running clocks would. Rates must form a ratio
≥ 1 with a denominator of at most 10.

Sensors are the only thing a controller may read: IMU (gyro, accelerometer; white noise
plus a per-episode bias), encoders (quantised), leg-filtered joint velocities, and the
drives' torque estimate. Noise and randomisation draw only from generators seeded by
``reset(seed=...)``; ``reset`` restores everything (filters, noise, model parameters).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from fractions import Fraction

import mujoco
import numpy as np
from numba import njit

from cheetah3_gym.plant.actuators import (
    K_D,
    K_DT,
    K_ENC_RES,
    K_KT,
    K_L1,
    K_L2,
    K_RES,
    K_VEL_ALPHA,
    N_CONST,
    leg_kernel,
)
from cheetah3_gym.plant.mjc import MJ_STEP, address_table, c_call2, disableflags_view, f64_at, i32_at
from cheetah3_gym.plant.models import robot_spec
from cheetah3_gym.plant.params import LEG_NAMES, SIDE_SIGN, Cheetah3Params, nominal_joint_angles
from cheetah3_gym.plant.records import GroundTruth, LegCommand, SensorReading

_NOISE_BLOCK = 1024
"""Sensor-noise samples drawn at once (the generator's stream is the same as drawing them
one reading at a time)."""


class SimulationDiverged(RuntimeError):
    """Raised only by ``Simulator.step`` when asked to continue a diverged simulation with
    ``raise_on_divergence=True``; by default divergence is reported in ``diverged``."""


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise model. Standard deviations per sample; biases drawn once per episode."""

    gyro_std: float = 0.005
    """rad/s white noise per 1 kHz sample (MIT simulator: uniform ±0.005)."""
    accel_std: float = 0.05
    """m/s² white noise per sample (our choice: a MEMS accelerometer at 1 kHz)."""
    gyro_bias_std: float = 0.002
    """rad/s, per-episode constant bias."""
    accel_bias_std: float = 0.02
    """m/s², per-episode constant bias."""
    encoder_counts: int = 16384
    """Counts per motor revolution (14-bit). Joint resolution 2π / (counts · N)."""
    velocity_filter_hz: float = 500.0
    """First-order filter on finite-differenced encoder angles at the leg rate."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SensorNoise.{f.name} = {v!r}: expected a finite number >= 0")


@dataclass(frozen=True)
class Randomization:
    """Per-episode randomisation hooks, all off (None) by default; ranges are (low, high)."""

    friction: tuple[float, float] | None = None
    payload_mass: tuple[float, float] | None = None
    """kg, added at a point on the trunk drawn from ``payload_offset``."""
    payload_offset: tuple[float, float] = (-0.1, 0.1)
    """m, uniform in x and y (z at the trunk top)."""
    torque_gain: tuple[float, float] | None = None
    """Per-actuator static torque gain (paper Sec. II-B: about ±10 %), e.g. (0.9, 1.1)."""
    noise_scale: tuple[float, float] | None = None
    """Scale on every sensor noise standard deviation."""
    link_delay: tuple[int, ...] | None = None
    """Choices of 1 kHz link delay in ticks, e.g. (0, 1)."""

    def __post_init__(self) -> None:
        for name in ("friction", "payload_mass", "torque_gain", "noise_scale", "payload_offset"):
            r = getattr(self, name)
            if r is None:
                continue
            if len(r) != 2 or not all(math.isfinite(x) for x in r) or r[0] > r[1]:
                raise ValueError(
                    f"Randomization.{name} = {r!r}: expected (low, high) finite with low <= high"
                )
            if name != "payload_offset" and r[0] < 0:
                raise ValueError(f"Randomization.{name} = {r!r}: expected non-negative values")
        if self.link_delay is not None and (
            not self.link_delay or any(d not in (0, 1) for d in self.link_delay)
        ):
            raise ValueError(f"Randomization.link_delay = {self.link_delay!r}: expected choices from (0, 1)")


@dataclass(frozen=True)
class SimConfig:
    physics_rate: float = 4500.0
    """Hz, physics and leg controllers (paper Sec. II-C)."""
    control_rate: float = 1000.0
    """Hz, locomotion computer and the EtherCAT link."""
    link_delay: int = 0
    """Ticks of delay on the 1 kHz link (0 or 1)."""
    noise: SensorNoise = field(default_factory=SensorNoise)
    sensor_noise: bool = True
    randomization: Randomization = field(default_factory=Randomization)

    def __post_init__(self) -> None:
        for name in ("physics_rate", "control_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SimConfig.{name} = {v!r}: expected a positive number of Hz")
        ratio = Fraction(self.physics_rate / self.control_rate).limit_denominator(1000)
        if (
            ratio < 1
            or ratio.denominator > 10
            or abs(float(ratio) - self.physics_rate / self.control_rate) > 1e-9
        ):
            raise ValueError(
                f"physics_rate / control_rate = {self.physics_rate}/{self.control_rate}: "
                "expected a ratio >= 1 that is a fraction with denominator <= 10"
            )
        if self.link_delay not in (0, 1):
            raise ValueError(f"SimConfig.link_delay = {self.link_delay!r}: expected 0 or 1")


class Simulator:
    """The plant: MuJoCo physics, leg controllers, drives and sensors at their rates.

    ``spec_fn`` may add terrain to the ``MjSpec`` before it is compiled (tasks use it).
    ``compiled_loop`` (default True) runs each tick's leg loop and ``mj_step`` calls in one
    compiled call (``cheetah3_gym.plant.mjc``) where MuJoCo's library allows it; False steps
    from Python, the reference that the compiled loop is tested against (bit for bit).
    ``self.compiled_loop`` says which of the two runs.
    """

    def __init__(
        self,
        params: Cheetah3Params | None = None,
        config: SimConfig | None = None,
        spec_fn: Callable[[mujoco.MjSpec], None] | None = None,
        raise_on_divergence: bool = False,
        compiled_loop: bool = True,
        reset: bool = True,
    ):
        """``reset=False`` builds the model and leaves the episode to the caller's first
        ``reset()`` (``step`` refuses to run before it): an owner that resets before every
        episode, as an env does, saves the constructor's 0.6 s settle (2,700 physics steps,
        about 0.06 s of CPU)."""
        for name, flag in (("compiled_loop", compiled_loop), ("reset", reset)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} = {flag!r}: expected True or False")
        self._reset_done = False
        self.params = params or Cheetah3Params()
        self.config = config or SimConfig()
        cfg = self.config
        p = self.params
        self.spec = robot_spec(p, timestep=1.0 / cfg.physics_rate, terrain=spec_fn)
        self._add_payload(self.spec)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.raise_on_divergence = raise_on_divergence
        m = self.model
        self.physics_dt = 1.0 / cfg.physics_rate
        self.control_dt = 1.0 / cfg.control_rate
        self._ratio = Fraction(cfg.physics_rate / cfg.control_rate).limit_denominator(10)

        # Ids, computed once.
        self.trunk_id = m.body("trunk").id
        self.payload_id = m.body("payload").id
        self.foot_site_ids = np.array([m.site(f"{leg}_foot").id for leg in LEG_NAMES])
        self.foot_geom_ids = np.array([m.geom(f"{leg}_foot").id for leg in LEG_NAMES])
        self.trunk_geom_id = m.geom("trunk").id
        self._gyro_adr = m.sensor_adr[m.sensor("imu_gyro").id]
        self._accel_adr = m.sensor_adr[m.sensor("imu_accel").id]
        self._geom_id_to_foot = {int(g): i for i, g in enumerate(self.foot_geom_ids)}

        # Nominal model values that randomisation changes.
        self._nominal_friction = m.geom_friction.copy()
        self._nominal_gain = m.actuator_gainprm[:, 0].copy()
        self._nominal_body_mass = m.body_mass.copy()
        self._nominal_body_ipos = m.body_ipos.copy()

        # Leg kernel constants and state (``leg_kernel``'s two tuples, built once; reset
        # writes the per-episode constants into ``_const`` in place).
        self._const = np.zeros(N_CONST)
        self._const[K_L1] = p.thigh_length
        self._const[K_L2] = p.shank_length
        self._const[K_D] = p.abad_offset
        self._const[K_DT] = self.physics_dt
        self._const[K_KT] = p.motor_torque_per_amp  # 1.5 K_t (actuators: power)
        self._const[K_RES] = p.motor_loss_resistance  # 1.5 R
        self._enc_state = np.zeros(12)
        self._q_enc = np.zeros(12)
        self._qd_filt = np.zeros(12)
        self._energy = np.zeros(2)
        self._ctrl = np.zeros(12)
        w_max = p.joint_max_speed.copy()
        self._leg_constants = (
            np.ascontiguousarray(p.hip_positions),
            np.ascontiguousarray(SIDE_SIGN, dtype=float),
            self._const,
            p.joint_max_torque.copy(),
            w_max,
            p.corner_speed_fraction * w_max,
            p.joint_gear_ratios.copy(),
        )
        self._leg_state = (self._enc_state, self._q_enc, self._qd_filt, self._ctrl, self._energy)
        self._cmd = LegCommand()
        self._cmd_delayed = LegCommand()
        self._gyro_bias = np.zeros(3)
        self._accel_bias = np.zeros(3)
        self._rng = np.random.default_rng()
        self._noise = np.zeros((0, 6))
        self._noise_i = 0
        self._noise_std = np.zeros(2)
        """This episode's gyro and accelerometer noise standard deviations (the compiled
        tick reads them by address)."""
        self._warnings = self.data.warning.number  # a view of the warning counters
        self._compiled = compiled_loop and bool(MJ_STEP)
        # Sensors are read once a tick, after its last physics step: the steps before it
        # skip MuJoCo's sensor stage (the accelerometer's post-constraint RNE), which
        # changes nothing else. A writable view of opt.disableflags lets compiled code
        # switch it.
        self._sensor_bit = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._disableflags = disableflags_view(m)
        self._tick_table = np.zeros(0, dtype=np.int64)
        """``_physics_steps``' table of this episode (``_build_tick_table``, at reset)."""
        self._steps_per_tick = (self._ratio.numerator, self._ratio.denominator)
        """Physics steps per tick as (numerator, denominator) ints."""
        self.control_log: list | None = None
        """Benchmarks: a list to append, every tick, the applied forces, surface velocities
        and every physics step's ``data.ctrl`` to (``replay_physics`` replays the same
        motion on bare physics), or None."""
        self._reading: SensorReading | None = None
        if reset:
            self.reset()

    @property
    def compiled_loop(self) -> bool:
        """True when each tick's leg loop and physics steps run in one compiled call."""
        return self._compiled

    def _build_tick_table(self) -> None:
        """``_physics_steps``' one argument for everything it reads and writes (numba
        unboxes each array argument on every call: thirty arrays in tuples cost about
        5 µs a tick, one table 0.2 µs): MuJoCo's handles and indices, then the (address,
        size) of each array at the ``_A_*`` indices: MjData's (MjData keeps their memory
        for its lifetime), the leg kernel's constants and state, this episode's sensor
        biases, noise and reading, all held by this simulator."""
        m, d = self.model, self.data
        warnings = self._warnings
        i, j, k = self._DIVERGENCE_WARNINGS
        c, st, rd = self._leg_constants, self._leg_state, self._reading
        arrays = (
            (d.qpos, d.qvel, d.actuator_force, d.ctrl, d.sensordata, d.act, self._disableflags)
            + (warnings[i : i + 1], warnings[j : j + 1], warnings[k : k + 1])
            + (c[0].reshape(-1), *c[1:], *st)
            + (self._gyro_bias, self._accel_bias, self._noise_std, _NO_NOISE)
            + (rd.gyro, rd.accel, rd.q, rd.qd, rd.tau)
        )
        handles = (MJ_STEP, int(m._address), int(d._address), self._sensor_bit)
        scalars = handles + (int(self._gyro_adr), int(self._accel_adr))
        self._tick_table = np.concatenate((np.array(scalars, dtype=np.int64), address_table(arrays)))

    @staticmethod
    def _add_payload(spec: mujoco.MjSpec) -> None:
        trunk = spec.body("trunk")
        body = trunk.add_body(name="payload", pos=[0, 0, 0.1])
        body.explicitinertial = True
        body.mass = 0.0
        body.inertia = [0.0, 0.0, 0.0]

    # ------------------------------------------------------------------------------------
    def reset(
        self,
        seed: int | None = None,
        *,
        height: float = 0.45,
        knees: str = "forward",
        position_xy=(0.0, 0.0),
        yaw: float = 0.0,
        joint_angles: np.ndarray | None = None,
        drop: float = 0.0,
        settle: float = 0.6,
    ) -> SensorReading:
        """Reset everything and place the robot standing at ``height`` (trunk origin above
        the ground, feet on the ground) or with the given ``joint_angles``.

        ``settle`` seconds of joint PD (the leg controllers holding the initial pose) run
        before time zero, so that the episode starts from a robot standing at rest on its
        feet, loaded, with realistic sensor readings (an IMU in free fall reads nothing).
        The settling is deterministic and does not count in ``time`` or ``energy_j``."""
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed = {seed!r}: expected a non-negative int or None")
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        rng = self._rng
        cfg = self.config
        m, d = self.model, self.data
        r = cfg.randomization
        # Restore nominal model values, then draw this episode's.
        m.geom_friction[:] = self._nominal_friction
        m.actuator_gainprm[:, 0] = self._nominal_gain
        m.body_mass[:] = self._nominal_body_mass
        m.body_ipos[:] = self._nominal_body_ipos
        self.friction = self.params.ground_friction
        if r.friction is not None:
            self.friction = float(rng.uniform(*r.friction))
            m.geom_friction[:, 0] = self.friction
        self.torque_gain = np.ones(12)
        if r.torque_gain is not None:
            self.torque_gain = rng.uniform(*r.torque_gain, size=12)
            m.actuator_gainprm[:12, 0] = self.torque_gain
        self.payload_mass = 0.0
        if r.payload_mass is not None:
            self.payload_mass = float(rng.uniform(*r.payload_mass))
            m.body_mass[self.payload_id] = self.payload_mass
            m.body_ipos[self.payload_id, :2] = rng.uniform(*r.payload_offset, size=2)
        mujoco.mj_setConst(m, d)
        self.noise_scale = 1.0 if r.noise_scale is None else float(rng.uniform(*r.noise_scale))
        self.link_delay = cfg.link_delay if r.link_delay is None else int(rng.choice(r.link_delay))
        n = cfg.noise
        scale = self.noise_scale if cfg.sensor_noise else 0.0
        self._gyro_std = n.gyro_std * scale
        self._accel_std = n.accel_std * scale
        self._noise_std[:] = self._gyro_std, self._accel_std
        self._gyro_bias[:] = rng.normal(0.0, n.gyro_bias_std * scale, 3) if scale > 0 else 0.0
        self._accel_bias[:] = rng.normal(0.0, n.accel_bias_std * scale, 3) if scale > 0 else 0.0
        gear = self.params.joint_gear_ratios
        enc_res = (
            2 * math.pi / (n.encoder_counts * gear.mean()) if (cfg.sensor_noise and n.encoder_counts) else 0.0
        )
        self._const[K_ENC_RES] = enc_res
        self._const[K_VEL_ALPHA] = 1.0 - math.exp(-2 * math.pi * n.velocity_filter_hz * self.physics_dt)

        mujoco.mj_resetData(m, d)
        q = (
            nominal_joint_angles(self.params, height, knees)
            if joint_angles is None
            else np.asarray(joint_angles, float)
        )
        if q.shape != (12,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint_angles has shape {q.shape}: expected 12 finite angles")
        d.qpos[0:2] = position_xy
        d.qpos[2] = height + drop
        d.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        d.qpos[7:19] = q
        if joint_angles is not None:
            # Put the lowest foot on the ground.
            mujoco.mj_kinematics(m, d)
            lowest = d.site_xpos[self.foot_site_ids, 2].min() - self.params.foot_radius
            d.qpos[2] -= lowest - drop
        mujoco.mj_forward(m, d)
        self._enc_state[:] = d.qpos[7:19]
        self._qd_filt[:] = 0.0
        rd = self._reading = SensorReading(
            0.0, np.zeros(3), np.zeros(3), np.zeros(12), np.zeros(12), np.zeros(12)
        )
        self._build_tick_table()
        if settle > 0:
            hold = LegCommand.joint_pd(d.qpos[7:19].copy(), kp=1000.0, kd=25.0).data
            n_settle = int(round(settle / self.physics_dt))
            if self._compiled:
                # The same steps in one compiled call (MuJoCo's sensors run on the last step
                # only, as in a tick: nothing else reads them), its reading overwritten below.
                _physics_steps(n_settle, hold, -1, self._tick_table, self._warning_total())
            else:
                for _ in range(n_settle):
                    leg_kernel(d.qpos, d.qvel, d.actuator_force, hold, self._leg_constants, self._leg_state)
                    d.ctrl[:12] = self._ctrl
                    mujoco.mj_step(m, d)
            d.time = 0.0
        if settle <= 0:
            self._q_enc[:] = d.qpos[7:19]
        self._energy[:] = 0.0
        self._ctrl[:] = 0.0
        self._cmd.clear()
        self._cmd_delayed.clear()
        self.tick = 0
        self.physics_steps = 0
        self.diverged = False
        self.divergence_count = 0
        self._warnings_seen = self._warning_total()
        self.distance_travelled = 0.0
        self._noise = np.zeros((0, 6))
        self._noise_i = 0
        self._sensors = (
            d.sensordata,
            int(self._gyro_adr),
            int(self._accel_adr),
            self._gyro_bias,
            self._accel_bias,
            self._gyro_std,
            self._accel_std,
            self._q_enc,
            self._qd_filt,
            d.act,
        )
        """``_read_sensors``' inputs of this episode (its noise standard deviations)."""
        self._reading_out = (rd.gyro, rd.accel, rd.q, rd.qd, rd.tau)
        """The arrays of this episode's ``SensorReading`` that ``_read_sensors`` fills."""
        self._update_reading()
        self._reset_done = True
        return self._reading

    # ------------------------------------------------------------------------------------
    def step(self, command: LegCommand) -> SensorReading:
        """Advance one locomotion tick under ``command`` and return the sensor reading."""
        if not isinstance(command, LegCommand):
            raise TypeError(f"command is {type(command).__name__}: expected a LegCommand")
        if not self._reset_done:
            raise RuntimeError("Simulator(reset=False): call reset() before step()")
        cmd = command.data
        compiled = self._compiled and self.control_log is None
        if not compiled or self.link_delay or self.diverged:
            if not _all_finite(cmd):
                command.validate()
            if self.diverged:
                if self.raise_on_divergence:
                    raise SimulationDiverged(f"simulation diverged at t = {self.data.time:.4f} s")
                self.tick += 1
                return self._reading
            if self.link_delay:
                self._cmd.data[:] = self._cmd_delayed.data
                self._cmd_delayed.data[:] = cmd
                cmd = self._cmd.data
            elif not compiled:
                self._cmd.data[:] = cmd
                cmd = self._cmd.data
        tick = self.tick + 1
        num, den = self._steps_per_tick
        target = (tick * num) // den
        if not compiled:
            self.tick = tick
            return self._python_steps(cmd, target)
        # The tick in one compiled call (``_physics_steps``): the command's finiteness test
        # (a delayed link's commands were tested above, on their way in), the leg loop and
        # mj_step (``cheetah3_gym.plant.mjc``), the sensors and the divergence test. The
        # sensor noise is drawn first (``_rng`` draws nothing else between resets), and the
        # draw undone if the command is refused.
        noisy = self._gyro_std > 0
        row = self._noise_row() if noisy else -1
        n = target - self.physics_steps
        code, vmax = _physics_steps(n, cmd, row, self._tick_table, self._warnings_seen)
        if code == _REFUSED:
            if noisy:
                self._noise_i -= 1
            command.validate()  # raises, naming the non-finite fields
        self.tick = tick
        self.physics_steps = target
        rd = self._reading
        rd.time = tick * self.control_dt
        if code == _DIVERGED:
            self._check_divergence(vmax)  # marks it, as the Python path does
        return rd

    def _python_steps(self, cmd: np.ndarray, target: int) -> SensorReading:
        """The tick's physics steps from Python (no compiled loop, or a ``control_log``),
        up to physics step ``target``, then the divergence test and the sensors."""
        m, d = self.model, self.data
        ctrl = self._ctrl
        qpos, qvel, act_force = d.qpos, d.qvel, d.actuator_force
        logging = self.control_log is not None
        if logging:
            self.control_log.append((d.xfrc_applied.copy(), m.geom_surfacevel.copy(), []))
        opt = m.opt
        flags = opt.disableflags
        while self.physics_steps < target:
            leg_kernel(qpos, qvel, act_force, cmd, self._leg_constants, self._leg_state)
            d.ctrl[:12] = ctrl
            opt.disableflags = flags if self.physics_steps == target - 1 else flags | self._sensor_bit
            if logging:
                self.control_log[-1][2].append(d.ctrl.copy())
            mujoco.mj_step(m, d)
            self.physics_steps += 1
        self._check_divergence()
        self._update_reading()
        return self._reading

    def physics_state(self) -> dict[str, np.ndarray]:
        """A copy of the MuJoCo state that ``mj_step`` continues from (benchmarks replay
        recorded controls from it)."""
        d = self.data
        return {
            "qpos": d.qpos.copy(),
            "qvel": d.qvel.copy(),
            "act": d.act.copy(),
            "qacc_warmstart": d.qacc_warmstart.copy(),
            "time": float(d.time),
            "xfrc_applied": d.xfrc_applied.copy(),
        }

    _DIVERGENCE_WARNINGS = (
        int(mujoco.mjtWarning.mjWARN_BADQACC),
        int(mujoco.mjtWarning.mjWARN_BADQPOS),
        int(mujoco.mjtWarning.mjWARN_BADQVEL),
    )

    def _warning_total(self) -> int:
        n = self._warnings
        i, j, k = self._DIVERGENCE_WARNINGS
        return int(n[i] + n[j] + n[k])

    def _check_divergence(self, vmax: float | None = None) -> None:
        """MuJoCo's bad-state warnings (it resets the state itself when they fire), or
        non-finite or absurd velocities, mark the simulation as diverged."""
        total = self._warning_total()
        d = self.data
        if vmax is None:
            vmax = np.abs(d.qvel).max()
        bad = total != self._warnings_seen or not vmax < 1e3 or not math.isfinite(d.qpos[2])
        if bad:
            self._warnings_seen = total
            self.diverged = True
            self.divergence_count += 1

    def _noise_row(self) -> int:
        """The row of the sensor-noise block for this reading (a new block is drawn when
        this one is used up, and the tick table points to it)."""
        i = self._noise_i
        if i == len(self._noise):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 6))
            self._tick_table[_A_NOISE : _A_NOISE + 2] = self._noise.ctypes.data, self._noise.size
            i = 0
        self._noise_i = i + 1
        return i

    def _update_reading(self) -> None:
        rd = self._reading
        rd.time = self.tick * self.control_dt
        noise = _NO_NOISE
        if self._gyro_std > 0:
            row = self._noise_row()
            noise = self._noise[row]
        _read_sensors(self._sensors, noise, self._reading_out)

    # ------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.tick * self.control_dt

    @property
    def energy_j(self) -> float:
        """Battery energy drawn by the twelve motors since reset (computer excluded)."""
        return float(self._energy[0])

    @property
    def power_w(self) -> float:
        """Battery power of the motors at the last physics step."""
        return float(self._energy[1])

    @property
    def reading(self) -> SensorReading:
        return self._reading

    def ground_truth(self) -> GroundTruth:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        quat = d.qpos[3:7].copy()
        rot = d.xmat[self.trunk_id].reshape(3, 3).copy()
        forces = np.zeros((4, 3))
        contact = np.zeros(4, dtype=bool)
        buf = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            for gid, sign in ((c.geom1, -1.0), (c.geom2, 1.0)):
                leg = self._geom_id_to_foot.get(int(gid))
                if leg is None:
                    continue
                mujoco.mj_contactForce(m, d, i, buf)
                frame = c.frame.reshape(3, 3)
                f_world = frame.T @ buf[:3]
                # The contact force acts on geom2 along +normal (normal points 1 → 2).
                forces[leg] += sign * f_world
                contact[leg] = True
        return GroundTruth(
            time=self.time,
            position=d.qpos[0:3].copy(),
            quaternion=quat,
            rotation=rot,
            velocity_world=d.qvel[0:3].copy(),
            omega_body=d.qvel[3:6].copy(),
            q=d.qpos[7:19].copy(),
            qd=d.qvel[6:18].copy(),
            foot_positions_world=d.site_xpos[self.foot_site_ids].copy(),
            foot_forces_world=forces,
            foot_contact=contact,
            tau=d.actuator_force.copy(),
        )

    def trunk_touches_ground(self) -> bool:
        """True when the trunk box touches any world geom (a fall)."""
        return _any_equal(self.data.contact.geom, self.trunk_geom_id)


_NO_NOISE = np.zeros(6)


_REFUSED = 2
"""``_physics_steps``' code: the command holds a NaN or infinity (nothing was stepped)."""
_DIVERGED = 1
"""``_physics_steps``' code: the tick diverged (the caller marks it)."""


# ``_physics_steps``' table (``Simulator._build_tick_table``): MuJoCo's handles and the
# sensors' addresses in sensordata, then (address, size) of each array.
_T_MJ_STEP, _T_MODEL, _T_DATA, _T_SENSOR_BIT, _T_GYRO_ADR, _T_ACCEL_ADR = range(6)
(
    _A_QPOS, _A_QVEL, _A_ACT_FORCE, _A_CTRL, _A_SENSORDATA, _A_ACT, _A_DISABLEFLAGS,
    _A_WARN_I, _A_WARN_J, _A_WARN_K,
    _A_HIPS, _A_SIDES, _A_CONST, _A_TAU_MAX, _A_W_MAX, _A_W_CORNER, _A_GEARS,
    _A_ENC_STATE, _A_Q_ENC, _A_QD_FILT, _A_CTRL_OUT, _A_ENERGY,
    _A_GYRO_BIAS, _A_ACCEL_BIAS, _A_NOISE_STD, _A_NOISE,
    _A_GYRO, _A_ACCEL, _A_Q, _A_QD, _A_TAU,
) = range(6, 6 + 2 * 31, 2)  # fmt: skip


@njit(cache=True)
def _physics_steps(n, cmd, noise_row, table, warnings_seen):
    """One tick: ``n`` physics steps under ``cmd`` (packed LegCommand), then the sensors and
    the divergence test. Each step is the leg kernel, then ``mj_step`` through MuJoCo's C
    API (as the Python loop does, in the same order), with MuJoCo's sensors on for the last
    step only; then :func:`_read_sensors` (with row ``noise_row`` of the noise block, or
    none when negative) and the test for new bad-state warnings from MuJoCo, |q̇| ≥ 1e3 or
    NaN, or a non-finite trunk height. ``table``: ``Simulator._build_tick_table``'s (MuJoCo's
    handles, the leg kernel's constants and state, the sensors' inputs and the reading);
    ``warnings_seen``: the bad-state warnings' total when last checked. Returns (code, max
    |q̇| after the last step): code 0, ``_DIVERGED``, or ``_REFUSED`` when ``cmd`` is not
    finite (then nothing is done)."""
    if not _all_finite(cmd):
        return _REFUSED, 0.0
    qpos, qvel, act_force = f64_at(table, _A_QPOS), f64_at(table, _A_QVEL), f64_at(table, _A_ACT_FORCE)
    d_ctrl, dflags = f64_at(table, _A_CTRL), i32_at(table, _A_DISABLEFLAGS)
    q_enc, qd_filt, ctrl = f64_at(table, _A_Q_ENC), f64_at(table, _A_QD_FILT), f64_at(table, _A_CTRL_OUT)
    leg_constants = (
        f64_at(table, _A_HIPS).reshape((4, table[_A_HIPS + 1] // 4)),  # hip positions, per leg
        f64_at(table, _A_SIDES),
        f64_at(table, _A_CONST),
        f64_at(table, _A_TAU_MAX),
        f64_at(table, _A_W_MAX),
        f64_at(table, _A_W_CORNER),
        f64_at(table, _A_GEARS),
    )
    leg_state = (f64_at(table, _A_ENC_STATE), q_enc, qd_filt, ctrl, f64_at(table, _A_ENERGY))
    fn, m_addr, d_addr, sensor_bit = table[_T_MJ_STEP], table[_T_MODEL], table[_T_DATA], table[_T_SENSOR_BIT]
    flags = dflags[0]
    for i in range(n):
        leg_kernel(qpos, qvel, act_force, cmd, leg_constants, leg_state)
        for j in range(12):
            d_ctrl[j] = ctrl[j]
        dflags[0] = flags if i == n - 1 else flags | sensor_bit
        c_call2(fn, m_addr, d_addr)
    vmax = 0.0
    for j in range(qvel.shape[0]):
        v = abs(qvel[j])
        if not v <= vmax:  # NaN propagates
            vmax = v
    std = f64_at(table, _A_NOISE_STD)
    sensors = (
        f64_at(table, _A_SENSORDATA),
        table[_T_GYRO_ADR],
        table[_T_ACCEL_ADR],
        f64_at(table, _A_GYRO_BIAS),
        f64_at(table, _A_ACCEL_BIAS),
        std[0],
        std[1],
        q_enc,
        qd_filt,
        f64_at(table, _A_ACT),
    )
    reading = (
        f64_at(table, _A_GYRO),
        f64_at(table, _A_ACCEL),
        f64_at(table, _A_Q),
        f64_at(table, _A_QD),
        f64_at(table, _A_TAU),
    )
    block = f64_at(table, _A_NOISE)
    noise = block[6 * noise_row : 6 * noise_row + 6] if noise_row >= 0 else block[:6]
    _read_sensors(sensors, noise, reading)
    total = i32_at(table, _A_WARN_I)[0] + i32_at(table, _A_WARN_J)[0] + i32_at(table, _A_WARN_K)[0]
    if total != warnings_seen or not vmax < 1e3 or not math.isfinite(qpos[2]):
        return _DIVERGED, vmax
    return 0, vmax


@njit(cache=True)
def _all_finite(a):
    """No NaN or infinity in ``a`` (any shape)."""
    for v in a.ravel():
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def _any_equal(pairs, geom):
    """True when ``geom`` is one of the geom ids of the contact pairs (ncon, 2)."""
    for i in range(pairs.shape[0]):
        if pairs[i, 0] == geom or pairs[i, 1] == geom:
            return True
    return False


@njit(cache=True)
def _read_sensors(sensors, noise, reading):
    """The sensor reading at the end of a tick (noise (6,) drawn by the caller).
    ``sensors`` = (MjData.sensordata, the gyro's and accelerometer's addresses in it, their
    biases (3,), their noise standard deviations, the encoder reading q_enc (12,), the
    filtered velocities qd_filt (12,), MjData.act: the drives' torques); ``reading`` =
    (gyro, accel, q, qd, tau) of the ``SensorReading`` to fill."""
    sd, gyro_adr, accel_adr, gyro_bias, accel_bias, gyro_std, accel_std, q_enc, qd_filt, act = sensors
    gyro, accel, q, qd, tau = reading
    for a in range(3):
        g = sd[gyro_adr + a] + gyro_bias[a]
        f = sd[accel_adr + a] + accel_bias[a]
        if gyro_std > 0.0:
            g += gyro_std * noise[a]
            f += accel_std * noise[3 + a]
        gyro[a] = g
        accel[a] = f
    for j in range(12):
        q[j] = q_enc[j]
        qd[j] = qd_filt[j]
        tau[j] = act[j]
