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
    """Encodes one LCM type from values in its field order, byte for byte as the
    ``lcm-gen`` class's ``encode()`` (fingerprint, then each field big-endian), without
    building the message object: consecutive numeric fields of one type are filled into
    one preallocated buffer and converted once (a tick's channels cost about 40 µs
    instead of about 300 µs through the generated classes). Numeric fields take arrays
    (any shape with the declared size) or scalars; strings take ``str``."""

    def __init__(self, cls: type):
        self.cls = cls
        self.fingerprint = cls._get_packed_fingerprint()
        self._plan: list = []  # ("s",) string field, or (buffer, dtype, [(start, stop)])
        for typename, dims in zip(cls.__typenames__, cls.__dimensions__, strict=True):
            if typename == "string":
                if dims is not None:
                    raise ValueError(f"{cls.__name__}: string arrays are not supported")
                self._plan.append(("s",))
                continue
            if typename not in _DTYPES:
                raise ValueError(f"{cls.__name__}: field type {typename!r} is not supported")
            n = 1 if dims is None else math.prod(dims)
            last = self._plan[-1] if self._plan else None
            if last is not None and last[0] != "s" and last[1] == _DTYPES[typename]:
                start = last[2][-1][1]
                last[2].append((start, start + n))
            else:
                self._plan.append(["n", _DTYPES[typename], [(0, n)]])
        for block in self._plan:
            if block[0] == "n":
                block.append(np.zeros(block[2][-1][1]))

    def pack(self, *values) -> bytes:
        out = [self.fingerprint]
        i = 0
        for block in self._plan:
            if block[0] == "s":
                b = values[i].encode("utf-8")
                out.append(struct.pack(">I", len(b) + 1) + b + b"\0")
                i += 1
                continue
            _, dtype, spans, buf = block
            for a, b in spans:
                v = values[i]
                buf[a:b] = v.ravel() if isinstance(v, np.ndarray) else v
                i += 1
            out.append(buf.astype(dtype).tobytes())
        return b"".join(out)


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
    state; changes nothing."""

    def __init__(self, env, sink, every: int = 1):
        import mujoco

        from cheetah3_gym.kinematics import LegKinematics

        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every = {every!r}: expected a positive int (1: every tick)")
        self.env, self.sink, self.every = env.unwrapped, sink, every
        self.sim = self.env.sim
        self.params = self.env.params
        self.kin = LegKinematics(self.params)
        self._k = 0
        self._rot = np.zeros(9)
        self._quat2mat = mujoco.mju_quat2Mat
        self._contact_force = mujoco.mj_contactForce
        self._foot_of_geom = {int(g): i for i, g in enumerate(self.sim.foot_geom_ids)}
        self._f6 = np.zeros(6)
        self._forces = np.zeros((4, 3))
        self._contact = np.zeros(4, dtype=bool)
        self._mpc = self.env.controller_name == "mpc"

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
                PACKERS["mpc_plan"].pack(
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
        sink, env, d = self.sink, self.env, self.sim.data
        p, jac = self.kin.forward(reading.q)
        v = np.matmul(jac, reading.qd.reshape(4, 3, 1))
        sink(
            utime,
            "leg_control_data",
            PACKERS["leg_control_data"].pack(reading.q, reading.qd, p, v, reading.tau),
        )
        c = (
            out.command.data
        )  # COMMAND_FIELDS order: p_des v_des kp_cart kd_cart f_ff q_des qd_des kp_j kd_j tau_ff tau_res
        sink(
            utime,
            "leg_control_command",
            PACKERS["leg_control_command"].pack(
                c[9] + c[10], c[4], c[5], c[6], c[0], c[1], c[2], c[3], c[7], c[8]
            ),
        )
        est = out.estimate
        sink(
            utime,
            "state_estimator",
            PACKERS["state_estimator"].pack(
                est.position,
                est.velocity,
                est.rotation.T @ est.velocity,
                est.rpy,
                est.omega_body,
                est.omega_world,
                est.quaternion,
            ),
        )
        # Truth at the tick's instant, read from the state (no mj_kinematics: nothing written).
        quat = d.qpos[3:7]
        rot = self._rot
        self._quat2mat(rot, quat)
        R = rot.reshape(3, 3)
        q_true = d.qpos[7:19]
        foot_body, _ = self.kin.forward(q_true)
        forces, contact, f6 = self._forces, self._contact, self._f6
        forces[:] = 0.0
        contact[:] = False
        for i in range(d.ncon):
            con = d.contact[i]
            for gid, sign in ((con.geom1, -1.0), (con.geom2, 1.0)):
                leg = self._foot_of_geom.get(int(gid))
                if leg is not None:
                    self._contact_force(self.sim.model, d, i, f6)
                    forces[leg] += sign * (con.frame.reshape(3, 3).T @ f6[:3])
                    contact[leg] = True
        sink(
            utime,
            "ground_truth",
            PACKERS["ground_truth"].pack(
                d.qpos[0:3],
                quat,
                _rpy(R),
                d.qvel[0:3],
                d.qvel[3:6],
                q_true,
                d.qvel[6:18],
                d.actuator_force,
                d.qpos[0:3] + foot_body @ R.T,
                forces,
                contact,
            ),
        )
        counters = diag
        sink(
            utime,
            "gait_state",
            PACKERS["gait_state"].pack(
                env.current_gait(reading.time),
                env.current_command,
                out.gait_phase,
                out.scheduled_contact,
                out.control_contact,
                out.contact_probability,
                counters.early_touchdowns,
                counters.late_touchdowns,
                counters.steps_detected,
                diag.force_source,
            ),
        )
        from cheetah3_gym.actuators import motor_power_terms

        copper, mech = motor_power_terms(self.params, d.actuator_force, d.qvel[6:18])
        sink(
            utime,
            "motor_power",
            PACKERS["motor_power"].pack(copper, mech, self.sim.power_w, self.sim.energy_j),
        )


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
