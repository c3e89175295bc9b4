"""The robot's own bus: a run's channels in LCM, as the Cheetah 3's locomotion computer
"receives user commands and logs data using Lightweight Communication and Marshalling"
(paper Sec. II-D).

After every locomotion tick (1 kHz) :class:`ChannelRecorder` encodes what the tick did
and hands ``(utime, channel, data)`` to a sink: an LCM event log (:class:`LogWriter`,
``cheetah3 run --log``), the live bus (:class:`LiveBus`, ``cheetah3 run --lcm``) or the
replay's comparison (``cheetah3_gym.app.replay``). ``utime`` is the simulated time in µs,
so that ``lcm-logplayer`` plays a log at the simulation's pace.

==========================  ==================================  =========================
channel                     type (``cheetah3_gym.app.cheetah3_lcm``)  rate
==========================  ==================================  =========================
``leg_control_data``        ``leg_control_data_lcmt``           1 kHz / ``every``
``leg_control_command``     ``leg_control_command_lcmt``        1 kHz / ``every``
``state_estimator``         ``state_estimator_lcmt``            1 kHz / ``every``
``ground_truth``            ``ground_truth_lcmt``               1 kHz / ``every``
``gait_state``              ``gait_state_lcmt``                 1 kHz / ``every``
``motor_power``             ``motor_power_lcmt``                1 kHz / ``every``
``mpc_plan``                ``mpc_plan_lcmt``                   each MPC solve (30 Hz); QP:
                                                                1 kHz / ``every``
``locomotion_command``      ``locomotion_command_lcmt``         commands in; a log holds
                                                                each one where it applied
``CHEETAH3_HEADER``         UTF-8 JSON (:func:`header`)         once, first in a log
==========================  ==================================  =========================

The first four types have the field layout of MIT Cheetah-Software's types of the same
names (their fingerprints match); the rest are this project's. The recorder only reads:
a run's trajectory and metrics are the same with or without it.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import time
from dataclasses import asdict, fields

import numpy as np

from cheetah3_gym.app import DEFAULT_URL
from cheetah3_gym.app import cheetah3_lcm as T

FORMAT = "cheetah3-lcm-log/1"
"""The ``format`` of a log's header; replay refuses any other."""
HEADER_CHANNEL = "CHEETAH3_HEADER"
COMMAND_CHANNEL = "locomotion_command"

#: Channel → message type.
CHANNELS: dict[str, type] = {
    "leg_control_data": T.leg_control_data_lcmt,
    "leg_control_command": T.leg_control_command_lcmt,
    "state_estimator": T.state_estimator_lcmt,
    "ground_truth": T.ground_truth_lcmt,
    "gait_state": T.gait_state_lcmt,
    "motor_power": T.motor_power_lcmt,
    "mpc_plan": T.mpc_plan_lcmt,
    COMMAND_CHANNEL: T.locomotion_command_lcmt,
}

#: Fields that hold wall-clock time, not simulation state: replay does not compare them.
WALL_CLOCK_FIELDS: dict[str, tuple[str, ...]] = {"mpc_plan": ("solve_time_s",)}

#: URL schemes of the LCM providers (``lcm.LCM(url)``).
PROVIDERS = ("udpm", "memq", "file", "tcpq", "mpudpm")

PUSH_MAX_N = 1000.0
PUSH_MAX_S = 10.0

_DTYPES = {
    "float": ">f4",
    "double": ">f8",
    "int32_t": ">i4",
    "int64_t": ">i8",
    "int8_t": "i1",
    "boolean": "i1",
}


class Packer:
    """Encodes one LCM type byte for byte as the ``lcm-gen`` class's ``encode()``
    (fingerprint, then each field big-endian), without building the message object.

    Consecutive numeric fields of one type share one preallocated float64 buffer, which is
    converted once; :meth:`view` gives a field's slice of it (in any shape of the declared
    size) to fill in place, and :meth:`encode` writes the buffers with the string fields
    given. :meth:`pack` takes every field's value in order (arrays or scalars; ``str`` for
    strings). A tick's seven channels cost about 30 µs this way, against about 400 µs
    through the generated classes."""

    def __init__(self, cls: type):
        self.cls = cls
        self.fingerprint = cls._get_packed_fingerprint()
        self._blocks: list = []  # [dtype, size]
        self._plan: list = []  # ("s", None) a string, ("n", block index) a run of numeric fields
        self._fields: dict[str, tuple] = {}  # name -> (block, start, stop) or ("s", index)
        n_strings = 0
        for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True):
            if typename == "string":
                if dims is not None:
                    raise ValueError(f"{cls.__name__}: string arrays are not supported")
                self._plan.append(("s", None))
                self._fields[name] = ("s", n_strings)
                n_strings += 1
                continue
            if typename not in _DTYPES:
                raise ValueError(f"{cls.__name__}: field type {typename!r} is not supported")
            n = 1 if dims is None else math.prod(dims)
            if not self._plan or self._plan[-1][0] == "s" or self._blocks[-1][0] != _DTYPES[typename]:
                self._blocks.append([_DTYPES[typename], 0])
                self._plan.append(("n", len(self._blocks) - 1))
            b = len(self._blocks) - 1
            start = self._blocks[b][1]
            self._blocks[b][1] += n
            self._fields[name] = (b, start, start + n)
        self._buffers = [np.zeros(size) for _, size in self._blocks]
        self._dtypes = [np.dtype(dtype) for dtype, _ in self._blocks]
        self._order = [self._fields[name] for name in cls.__slots__]

    def view(self, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The float64 slice that holds numeric field ``name`` (reshaped to ``shape``)."""
        b, start, stop = self._fields[name]
        if b == "s":
            raise ValueError(f"{self.cls.__name__}.{name} is a string: give it to encode()")
        v = self._buffers[b][start:stop]
        return v if shape is None else v.reshape(shape)

    def span(self, first: str, last: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The float64 slice that holds fields ``first`` to ``last`` (one numeric run), so
        that a contiguous source fills them in one copy."""
        b, start, _ = self._fields[first]
        b2, _, stop = self._fields[last]
        if b == "s" or b2 != b:
            raise ValueError(f"{self.cls.__name__}: {first}..{last} is not one run of numeric fields")
        v = self._buffers[b][start:stop]
        return v if shape is None else v.reshape(shape)

    def encode(self, *strings: str) -> bytes:
        out = [self.fingerprint]
        k = 0
        for kind, b in self._plan:
            if kind == "s":
                data = strings[k].encode("utf-8")
                out.append(struct.pack(">I", len(data) + 1) + data + b"\0")
                k += 1
            else:
                out.append(self._buffers[b].astype(self._dtypes[b]).tobytes())
        return b"".join(out)

    def pack(self, *values) -> bytes:
        strings = []
        for where, v in zip(self._order, values, strict=True):
            if where[0] == "s":
                strings.append(v)
            else:
                self._buffers[where[0]][where[1] : where[2]] = np.ravel(v)
        return self.encode(*strings)


PACKERS: dict[str, Packer] = {name: Packer(cls) for name, cls in CHANNELS.items()}


# ------------------------------------------------------------------------------------------
def versions() -> dict[str, str]:
    """The versions a log's bit-for-bit replay depends on."""
    from importlib.metadata import version

    import mujoco
    import numba

    import cheetah3_gym

    return {
        "cheetah3-gym": cheetah3_gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "lcm": version("lcm"),
        "python": ".".join(map(str, sys.version_info[:3])),
    }


def spec_to_json(spec) -> dict:
    """A ``RunSpec`` as JSON data (no video, no progress bar): what replay runs again."""
    if spec.randomization is not None:
        raise ValueError("a run with randomization cannot be logged: expected randomization=None")
    d = asdict(spec)
    d.pop("video"), d.pop("progress"), d.pop("randomization")
    return d


def spec_from_json(data: dict):
    """The ``RunSpec`` of :func:`spec_to_json`'s output; ``ValueError`` on unknown keys."""
    from cheetah3_gym.runner import RunSpec

    names = {f.name for f in fields(RunSpec)} - {"video", "progress", "randomization"}
    if not isinstance(data, dict) or set(data) - names:
        bad = sorted(set(data) - names) if isinstance(data, dict) else data
        raise ValueError(f"run spec keys {bad}: expected names from {sorted(names)}")
    d = dict(data)
    if d.get("gait_schedule") is not None:
        d["gait_schedule"] = tuple((float(t), str(g)) for t, g in d["gait_schedule"])
    if d.get("body_pose") is not None:
        d["body_pose"] = tuple(d["body_pose"])
    return RunSpec(**d)


def header(spec, every: int) -> bytes:
    """The header event's data: format, run spec, seed, decimation, channels and versions."""
    return json.dumps(
        {
            "format": FORMAT,
            "spec": spec_to_json(spec),
            "seed": spec.seed,
            "every": every,
            "channels": {name: cls.__name__ for name, cls in CHANNELS.items()},
            "versions": versions(),
        },
        sort_keys=True,
    ).encode("utf-8")


# ------------------------------------------------------------------------------------------
def driven_env_class():
    """``envs.flat.FlatEnv`` whose command a bus or a log can change while it runs (defined
    on first use: this module imports no env at import time)."""
    global _DrivenFlatEnv
    if _DrivenFlatEnv is None:
        from envs.flat import FlatEnv

        class DrivenFlatEnv(FlatEnv):
            """The flat task; :meth:`drive` replaces its command from the next tick on
            (velocities and yaw rate, a gait, a lateral push), after ``stand_s`` as any
            command. ``current_command``: what the controller is given."""

            def _reset_state(self) -> None:
                super()._reset_state()
                self._drive_cmd = None
                self._drive_gait = None
                self._drive_push = (0, 0, 0.0)

            def drive(self, msg) -> None:
                check_command(msg, self.loco_config.command)
                self._drive_cmd = (float(msg.vx), float(msg.vy), float(msg.yaw_rate))
                if msg.gait:
                    self._drive_gait = msg.gait
                if msg.push_n:
                    k = self.sim.tick
                    self._drive_push = (
                        k,
                        k + int(round(msg.push_duration_s / self.sim.control_dt)),
                        msg.push_n,
                    )

            @property
            def current_command(self) -> tuple[float, float, float]:
                return self._cmd

            def current_gait(self, t: float) -> str:
                return self._gait_command(t) or "stand"

            def _command(self, t: float) -> tuple[float, float, float]:
                return super()._command(t) if self._drive_cmd is None else self._drive_cmd

            def _gait_command(self, t: float) -> str | None:
                gait = super()._gait_command(t)
                return gait if gait is None or self._drive_gait is None else self._drive_gait

            def _pre_tick(self, t: float) -> None:
                super()._pre_tick(t)
                start, end, force = self._drive_push
                if end:
                    base = self.data.xfrc_applied[self._trunk_id, 1] if self.push_n else 0.0
                    k = self.sim.tick
                    self.data.xfrc_applied[self._trunk_id, 1] = base + (force if start <= k < end else 0.0)
                    if k >= end:
                        self._drive_push = (0, 0, 0.0)

        _DrivenFlatEnv = DrivenFlatEnv
    return _DrivenFlatEnv


_DrivenFlatEnv = None


def check_command(msg, limits) -> None:
    """``ValueError`` naming a field of a ``locomotion_command_lcmt`` outside what the
    controller follows (``controllers.command.CommandConfig`` ``limits``; pushes to
    1000 N for 10 s): refused, not clipped in silence."""
    from controllers.gait import GAITS

    for name, lo, hi in (
        ("vx", -limits.max_backward_speed, limits.max_forward_speed),
        ("vy", -limits.max_lateral_speed, limits.max_lateral_speed),
        ("yaw_rate", -limits.max_yaw_rate, limits.max_yaw_rate),
        ("push_n", -PUSH_MAX_N, PUSH_MAX_N),
        ("push_duration_s", 0.0, PUSH_MAX_S),
    ):
        v = getattr(msg, name)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} = {v!r}: expected a value in [{lo:.4g}, {hi:.4g}]")
    if msg.gait and msg.gait not in GAITS:
        raise ValueError(f"gait = {msg.gait!r}: expected '' (keep) or one of {sorted(GAITS)}")
    if msg.push_n and msg.push_duration_s <= 0:
        raise ValueError(f"push_duration_s = {msg.push_duration_s!r}: a push needs a positive duration")


def command_message(vx=0.0, vy=0.0, yaw_rate=0.0, gait="", push_n=0.0, push_duration_s=0.0):
    """A ``locomotion_command_lcmt`` with these fields."""
    msg = T.locomotion_command_lcmt()
    msg.vx, msg.vy, msg.yaw_rate, msg.gait = float(vx), float(vy), float(yaw_rate), gait
    msg.push_n, msg.push_duration_s = float(push_n), float(push_duration_s)
    return msg


# ------------------------------------------------------------------------------------------
class ChannelRecorder:
    """Encodes a run's channels after every tick of its stack (``cheetah3_gym.runner.
    tap_stack``) into ``sink(utime_us, channel, data)``; the 1 kHz channels every
    ``every`` ticks. Reads the stack's output, the sensor reading and the simulator's
    state (truth at the tick's instant from ``qpos``/``qvel`` and the contacts, no
    ``mj_kinematics``); changes nothing."""

    def __init__(self, env, sink, every: int = 1):
        import mujoco

        from cheetah3_gym.kinematics import LegKinematics

        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every = {every!r}: expected a positive int (1: every tick)")
        self.env, self.sink, self.every = env.unwrapped, sink, every
        self.sim = self.env.sim
        self.model, d = self.sim.model, self.sim.data
        self.params = self.env.params
        self.kin = LegKinematics(self.params)
        self._k = 0
        self._mpc = self.env.controller_name == "mpc"
        self._quat2mat = mujoco.mju_quat2Mat
        self._contact_force = mujoco.mj_contactForce
        self._foot_of_geom = {int(g): i for i, g in enumerate(self.sim.foot_geom_ids)}
        self._f6 = np.zeros(6)
        self._rot = np.zeros(9)
        # MjData's arrays, once (each attribute access builds a new array object).
        self._data, self._qpos, self._qvel, self._tau = d, d.qpos, d.qvel, d.actuator_force
        self._kt_gear = self.params.motor_torque_per_amp * np.tile(self.params.joint_gear_ratios, 4)
        self._loss_r = self.params.motor_loss_resistance
        self.packers = {name: Packer(cls) for name, cls in CHANNELS.items()}
        P = self.packers
        ld, lc, se = P["leg_control_data"], P["leg_control_command"], P["state_estimator"]
        gt, gs, mp = P["ground_truth"], P["gait_state"], P["motor_power"]
        self._ld = [ld.view(n) for n in ("q", "qd", "tau_est")] + [
            ld.view("p", (4, 3)),
            ld.view("v", (4, 3, 1)),
        ]
        # LegCommand rows (records.COMMAND_FIELDS) for Cheetah-Software's fields; tau_ff
        # carries the residual torque too (what the leg controllers add).
        # f_ff q_des qd_des p_des v_des kp_cartesian kd_cartesian kp_joint kd_joint, in one take.
        self._lc_rows = np.array([4, 5, 6, 0, 1, 2, 3, 7, 8])
        self._lc_rest = lc.span("f_ff", "kd_joint", (9, 4, 3))
        self._lc_tau = lc.view("tau_ff", (4, 3))
        self._se = [se.view(n) for n in se.cls.__slots__]
        self._gt = {n: gt.view(n) for n in gt.cls.__slots__}
        self._gt_pose = gt.span("p", "quat")  # qpos[0:7]
        self._gt_twist = gt.span("vWorld", "omegaBody")  # qvel[0:6]
        self._gt_foot_p = gt.view("foot_p", (4, 3))
        self._gt_foot_f = gt.view("foot_f", (4, 3))
        self._gs = {n: gs.view(n) for n in gs.cls.__slots__ if n not in ("gait", "force_source")}
        self._mp = {n: mp.view(n) for n in mp.cls.__slots__}

    def __call__(self, reading, out) -> None:
        k = self._k
        self._k += 1
        utime = int(round(reading.time * 1e6))
        diag = out.diagnostics
        status = diag.mpc_status if self._mpc else diag.qp_status
        if status and (self._mpc or k % self.every == 0):
            times = diag.mpc_solve_times_s if self._mpc else diag.qp_solve_times_s
            self.sink(
                utime,
                "mpc_plan",
                self.packers["mpc_plan"].pack(
                    out.planned_forces,
                    out.footholds,
                    status,
                    times[-1] if times else 0.0,
                    diag.mpc_solves if self._mpc else diag.qp_solves,
                    diag.mpc_failures if self._mpc else diag.qp_failures,
                ),
            )
        if k % self.every:
            return
        sink, P = self.sink, self.packers

        q, qd, tau, p, v = self._ld
        q[:] = reading.q
        qd[:] = reading.qd
        tau[:] = reading.tau
        p_foot, jac = self.kin.forward(reading.q)
        p[:] = p_foot
        np.matmul(jac, reading.qd.reshape(4, 3, 1), out=v)
        sink(utime, "leg_control_data", P["leg_control_data"].encode())

        c = out.command.data
        np.take(c, self._lc_rows, axis=0, out=self._lc_rest)
        np.add(c[9], c[10], out=self._lc_tau)
        sink(utime, "leg_control_command", P["leg_control_command"].encode())

        est = out.estimate
        sp, svw, svb, srpy, swb, sww, squat = self._se
        sp[:] = est.position
        svw[:] = est.velocity
        np.matmul(est.velocity, est.rotation, out=svb)  # Rᵀ v
        srpy[:] = est.rpy
        swb[:] = est.omega_body
        sww[:] = est.omega_world
        squat[:] = est.quaternion
        sink(utime, "state_estimator", P["state_estimator"].encode())

        qpos, qvel, g = self._qpos, self._qvel, self._gt
        self._gt_pose[:] = qpos[0:7]
        rot = self._rot
        self._quat2mat(rot, qpos[3:7])
        R = rot.reshape(3, 3)
        g["rpy"][:] = _rpy(R)
        self._gt_twist[:] = qvel[0:6]
        g["q"][:] = qpos[7:19]
        g["qd"][:] = qvel[6:18]
        g["tau"][:] = self._tau
        foot_body, _ = self.kin.forward(qpos[7:19])
        np.matmul(foot_body, R.T, out=self._gt_foot_p)
        self._gt_foot_p += qpos[0:3]
        forces, contact = self._gt_foot_f, g["contact"]
        forces[:] = 0.0
        contact[:] = 0.0
        d, f6 = self._data, self._f6
        for i in range(d.ncon):
            con = d.contact[i]
            for gid, sign in ((con.geom1, -1.0), (con.geom2, 1.0)):
                leg = self._foot_of_geom.get(int(gid))
                if leg is not None:
                    self._contact_force(self.model, d, i, f6)
                    forces[leg] += sign * (con.frame.reshape(3, 3).T @ f6[:3])
                    contact[leg] = 1.0
        sink(utime, "ground_truth", P["ground_truth"].encode())

        env, s = self.env, self._gs
        s["command"][:] = env.current_command
        s["phase"][:] = out.gait_phase
        s["scheduled_contact"][:] = out.scheduled_contact
        s["control_contact"][:] = out.control_contact
        s["contact_probability"][:] = out.contact_probability
        s["early_touchdowns"][0] = diag.early_touchdowns
        s["late_touchdowns"][0] = diag.late_touchdowns
        s["steps_detected"][0] = diag.steps_detected
        sink(utime, "gait_state", P["gait_state"].encode(env.current_gait(reading.time), diag.force_source))

        # Per motor, as actuators.motor_power_terms: i_q = τ / (K_t N), 1.5 R i_q² and τ ω.
        m = self._mp
        cur = np.divide(self._tau, self._kt_gear)
        np.multiply(cur * cur, self._loss_r, out=m["copper_w"])
        np.multiply(self._tau, qvel[6:18], out=m["mechanical_w"])
        m["battery_w"][0] = self.sim.power_w
        m["energy_j"][0] = self.sim.energy_j
        sink(utime, "motor_power", P["motor_power"].encode())


def _rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX) of a rotation matrix, rad (the estimator's convention)."""
    return np.array(
        (
            math.atan2(R[2, 1], R[2, 2]),
            math.asin(max(-1.0, min(1.0, -R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]),
        )
    )


# ------------------------------------------------------------------------------------------
class LogWriter:
    """An LCM event log (``lcm.EventLog``, LCM's own file format: ``lcm-logplayer`` and
    ``lcm-spy`` read it). Events go through the C library's stdio buffer (4 KiB): a run
    killed without warning leaves a log that reads to within about two ticks of the kill
    (a partial last event is skipped by every reader)."""

    def __init__(self, path: str):
        import lcm

        self.path = path
        self.log = lcm.EventLog(path, "w", overwrite=True)
        self.events = 0

    def __call__(self, utime: int, channel: str, data: bytes) -> None:
        self.log.write_event(utime, channel, data)
        self.events += 1

    def close(self) -> None:
        self.log.close()


def check_url(url: str) -> str:
    """An LCM URL for :class:`LiveBus`: a known provider; multicast (``udpm``) only with
    ``ttl=0`` (added when absent), so that traffic stays on this machine."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in PROVIDERS:
        raise ValueError(
            f"{url!r}: expected an LCM URL PROVIDER://... with a provider from {list(PROVIDERS)}"
        )
    if scheme in ("udpm", "mpudpm"):
        query = rest.partition("?")[2]
        opts = dict(item.partition("=")[::2] for item in query.split("&") if item)
        if "ttl" not in opts:
            url += ("&" if query else ("" if url.endswith("?") else "?")) + "ttl=0"
        elif opts["ttl"] != "0":
            raise ValueError(f"{url!r}: ttl={opts['ttl']}: expected ttl=0 (traffic stays on this machine)")
    return url


class LiveBus:
    """The live bus: publishes every event it is given on its channel (the applied
    commands left out: they are on the bus already) and collects the
    ``locomotion_command`` messages that arrive (:meth:`poll`, without blocking). A
    message that does not decode is reported on stderr and dropped."""

    def __init__(self, url: str = DEFAULT_URL, lc=None):
        import lcm

        self.url = check_url(url)
        if lc is None:
            try:
                lc = lcm.LCM(self.url)
            except RuntimeError:
                raise ValueError(f"{url!r}: LCM could not open this URL") from None
        self.lc = lc
        self._inbox: list = []
        self._sub = lc.subscribe(COMMAND_CHANNEL, self._receive)

    def _receive(self, channel: str, data: bytes) -> None:
        try:
            self._inbox.append(T.locomotion_command_lcmt.decode(data))
        except (ValueError, struct.error, UnicodeDecodeError):
            print(
                f"cheetah3: {channel}: a message that is not a locomotion_command_lcmt, dropped",
                file=sys.stderr,
            )

    def __call__(self, utime: int, channel: str, data: bytes) -> None:
        if channel != COMMAND_CHANNEL:  # the commands it applied: on the bus they came back in
            self.lc.publish(channel, data)

    def poll(self) -> list:
        """The commands received since the last call."""
        while self.lc.handle_timeout(0) > 0:
            pass
        out, self._inbox = self._inbox, []
        return out

    def close(self) -> None:
        self.lc.unsubscribe(self._sub)


class BusHooks:
    """``cheetah3_gym.runner.run_flat``'s hooks for a run on the bus: the driven flat env,
    the channel recorder into the sinks (log, live bus), commands from the bus or from a
    list of ``(utime_us, locomotion_command_lcmt)`` (replay) applied before each 50 Hz
    step and recorded on ``locomotion_command`` there, and pacing to the wall clock
    (``realtime``)."""

    def __init__(
        self, spec, sinks=(), bus: LiveBus | None = None, commands=(), every: int = 1, realtime: bool = False
    ):
        self.spec, self.sinks, self.bus, self.every = spec, list(sinks), bus, every
        self.commands = sorted(commands, key=lambda c: c[0])
        self.realtime = realtime
        self.env_class = driven_env_class()
        self.refused = 0

    def _sink(self, utime: int, channel: str, data: bytes) -> None:
        for s in self.sinks:
            s(utime, channel, data)

    def start(self, env) -> None:
        from cheetah3_gym.runner import tap_stack

        self.env = env.unwrapped
        self._sink(0, HEADER_CHANNEL, header(self.spec, self.every))
        tap_stack(env, ChannelRecorder(env, self._sink, self.every))
        self._wall0 = time.perf_counter()
        self._t0 = self.env.sim.time

    def before_step(self, env) -> None:
        t = self.env.sim.time
        utime = int(round(t * 1e6))
        todo = []
        while self.commands and self.commands[0][0] <= utime:
            todo.append(self.commands.pop(0)[1])
        if self.bus is not None:
            todo += self.bus.poll()
        for msg in todo:
            try:
                self.env.drive(msg)
            except ValueError as exc:
                self.refused += 1
                print(f"cheetah3: {COMMAND_CHANNEL} refused at t = {t:.3f} s: {exc}", file=sys.stderr)
                continue
            self._sink(utime, COMMAND_CHANNEL, msg.encode())
        if self.realtime:
            ahead = (t - self._t0) - (time.perf_counter() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
