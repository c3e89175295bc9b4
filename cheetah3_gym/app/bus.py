"""The robot's own bus: a run's channels in LCM, as the Cheetah 3's locomotion computer
"receives user commands and logs data using Lightweight Communication and Marshalling"
(paper Sec. II-D).

After every locomotion tick (1 kHz) :class:`ChannelRecorder` encodes what the tick did
(the six 1 kHz channels in one compiled call, ``cheetah3_gym.app.fastlog``) and hands
``(utime, channel, data)`` to a sink: an LCM event log (:class:`LogWriter`,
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

The first three types have the field layout of MIT Cheetah-Software's types of the same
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
    (fingerprint, then each field big-endian) from its field values in order (arrays or
    scalars; ``str`` for strings), without building the message object: consecutive
    numeric fields of one type are filled into one preallocated buffer and converted once.
    For the channels outside the tick's compiled encoder (``mpc_plan``) and for tests."""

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
    from cheetah3_gym.app.runner import RunSpec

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
        from cheetah3_gym.envs.flat import FlatEnv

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
    from cheetah3_gym.controllers.gait import GAITS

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
    """Encodes a run's channels after every tick of its stack (``cheetah3_gym.app.runner.
    tap_stack``): the 1 kHz channels every ``every`` ticks, by one compiled call
    (``cheetah3_gym.app.fastlog.encode_tick``) into LCM event records, which go to
    ``log`` (a :class:`LogWriter`) as they are, and to ``sink(utime_us, channel, data)``
    one event at a time; ``mpc_plan`` at each solve. Reads the stack's output, the sensor
    reading and the simulator's state (truth at the tick's instant from ``qpos``, ``qvel``
    and the contacts, no ``mj_kinematics``); changes nothing. ``command()`` and
    ``gait(t)`` give the command and gait the controller is following (default: the driven
    flat env's ``current_command`` and ``current_gait``; ``cheetah3_gym.app.record`` gives
    any task's)."""

    def __init__(self, env, sink=None, every: int = 1, log: LogWriter | None = None, command=None, gait=None):
        import mujoco

        from cheetah3_gym.app import fastlog

        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every = {every!r}: expected a positive int (1: every tick)")
        self.env, self.sink, self.every, self.log = env.unwrapped, sink, every, log
        base = self.env
        self._command_of = command or (lambda: base.current_command)
        self._gait_of = gait or base.current_gait
        self.sim = self.env.sim
        self.model, d = self.sim.model, self.sim.data
        p = self.env.params
        self._k = 0
        self._mpc = self.env.controller_name == "mpc"
        self._encode = fastlog.encode_tick
        self._leg_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        self._leg_of_geom[self.sim.foot_geom_ids] = np.arange(4)
        self._pyramidal = self.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        # MjData's arrays, once (each attribute access builds a new array object).
        self._data, self._qpos, self._qvel, self._tau = d, d.qpos, d.qvel, d.actuator_force
        from cheetah3_gym.plant.kinematics import SIDE_SIGN

        self._hips = np.ascontiguousarray(p.hip_positions, dtype=float)
        self._sides = np.ascontiguousarray(SIDE_SIGN, dtype=float)
        self._geom = np.array([p.abad_offset, p.thigh_length, p.shank_length], dtype=float)
        self._kt_gear = p.motor_torque_per_amp * np.tile(p.joint_gear_ratios, 4)
        self._loss_r = float(p.motor_loss_resistance)
        names = [c.encode() for c in fastlog.TICK_CHANNELS]
        self._names = np.frombuffer(b"".join(names), dtype=np.uint8).copy()
        self._name_off = np.cumsum([0] + [len(n) for n in names]).astype(np.int64)
        self._channels = fastlog.TICK_CHANNELS
        self._fps = np.array(
            [list(CHANNELS[c]._get_packed_fingerprint()) for c in fastlog.TICK_CHANNELS], dtype=np.uint8
        )
        self._scratch = (np.zeros((4, 3)), np.zeros((4, 3, 3)), np.zeros((3, 3)), np.zeros((4, 3)))
        self._channel_layout = (self._names, self._name_off, self._fps, fastlog.COMMAND_ROWS)
        self._model_constants = (
            self._hips,
            self._sides,
            self._geom,
            self._leg_of_geom,
            self._kt_gear,
            self._loss_r,
            self._pyramidal,
        )
        self._buf = np.zeros(1 << 14, dtype=np.uint8)
        self._counters = np.zeros(3, dtype=np.int64)
        self._command = np.zeros(3)
        self._strings: dict[str, np.ndarray] = {}
        self._plan = Packer(CHANNELS["mpc_plan"])

    def _text(self, s: str) -> np.ndarray:
        a = self._strings.get(s)
        if a is None:
            a = self._strings[s] = np.frombuffer(s.encode("utf-8"), dtype=np.uint8).copy()
        return a

    def _emit(self, utime: int, channel: str, data: bytes) -> None:
        if self.log is not None:
            self.log(utime, channel, data)
        if self.sink is not None:
            self.sink(utime, channel, data)

    def __call__(self, reading, out) -> None:
        k = self._k
        self._k += 1
        utime = int(round(reading.time * 1e6))
        diag = out.diagnostics
        status = diag.mpc_status if self._mpc else diag.qp_status
        if status and (self._mpc or k % self.every == 0):
            times = diag.mpc_solve_times_s if self._mpc else diag.qp_solve_times_s
            self._emit(
                utime,
                "mpc_plan",
                self._plan.pack(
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
        # Contacts: their geoms, frames and constraint rows; the kernel computes the feet's
        # forces from them as mj_contactForce does and sums them per foot in the world frame.
        d = self._data
        contacts = d.contact
        est, c = out.estimate, self._counters
        c[0], c[1], c[2] = diag.early_touchdowns, diag.late_touchdowns, diag.steps_detected
        self._command[:] = self._command_of()
        log = self.log
        buf = self._buf if log is None else log.tail()
        # encode_tick's per-tick tuples (its docstring names their fields).
        sensors = (reading.q, reading.qd, reading.tau)
        estimate = (
            est.position,
            est.velocity,
            est.rotation,
            est.rpy,
            est.omega_body,
            est.omega_world,
            est.quaternion,
        )
        truth = (self._qpos, self._qvel, self._tau, self.sim.power_w, self.sim.energy_j)
        feet = (
            contacts.geom,
            contacts.frame,
            contacts.efc_address,
            contacts.dim,
            contacts.friction,
            d.efc_force,
        )
        gait = (
            self._text(self._gait_of(reading.time)),
            self._command,
            out.gait_phase,
            out.scheduled_contact,
            out.control_contact,
            out.contact_probability,
            c,
            self._text(diag.force_source),
        )
        events = 0 if log is None else log.events
        n = self._encode(
            buf, events, utime, self._channel_layout, self._scratch, self._model_constants, sensors,
            out.command.data, estimate, truth, feet, gait,
        )  # fmt: skip
        if self.sink is not None:
            for channel, data in split_records(memoryview(buf)[:n]):
                self.sink(utime, channel, data)
        if log is not None:
            log.commit(n, len(self._channels))


def split_records(records) -> list[tuple[str, bytes]]:
    """``(channel, data)`` of each LCM event record in ``records`` (bytes of a log)."""
    out, p, buf = [], 0, bytes(records)
    while p < len(buf):
        _, _, _, n_channel, n_data = _RECORD.unpack_from(buf, p)
        p += _RECORD.size
        out.append((buf[p : p + n_channel].decode(), buf[p + n_channel : p + n_channel + n_data]))
        p += n_channel + n_data
    return out


_RECORD = struct.Struct(">IqqII")


# ------------------------------------------------------------------------------------------
class LogWriter:
    """An LCM event log, LCM's own file format (``lcm.EventLog``, ``lcm-logplayer`` and
    ``lcm-spy`` read it): records of ``sync, event number, utime, channel length, data
    length, channel, data``, big-endian. Records gather in a buffer of its own, which the
    tick's encoder writes into in place (:meth:`tail`, :meth:`commit`), and go to the file
    in one write once they reach ``FLUSH_BYTES`` (8 KiB). A run killed without warning
    leaves a log that reads to within those 8 KiB (about four ticks at full rate): every
    reader skips a partial last event."""

    FLUSH_BYTES = 8192
    ROOM = 1 << 14
    """Free bytes :meth:`tail` always has (a tick's records are about 2 KiB)."""

    def __init__(self, path: str):
        self.path = path
        self.file = open(path, "wb", buffering=0)  # noqa: SIM115 (closed by close())
        self.buf = np.zeros(self.FLUSH_BYTES + self.ROOM, dtype=np.uint8)
        self.pos = 0
        self.events = 0

    def __call__(self, utime: int, channel: str, data: bytes) -> None:
        name = channel.encode()
        self.write_records(
            _RECORD.pack(0xEDA1DA01, self.events, utime, len(name), len(data)) + name + data, 1
        )

    def write_records(self, records, count: int) -> None:
        """Records already encoded, numbered from ``events``."""
        n = len(records)
        if self.pos + n > len(self.buf):
            self.flush()
        if n > len(self.buf):
            self._write(records)
        else:
            self.buf[self.pos : self.pos + n] = np.frombuffer(records, dtype=np.uint8)
            self.pos += n
        self.events += count
        if self.pos >= self.FLUSH_BYTES:
            self.flush()

    def tail(self) -> np.ndarray:
        """The free part of the buffer (at least ``ROOM`` bytes) for records encoded in place."""
        return self.buf[self.pos :]

    def commit(self, n: int, count: int) -> None:
        """``n`` bytes of ``count`` records were encoded into :meth:`tail`."""
        self.pos += n
        self.events += count
        if self.pos >= self.FLUSH_BYTES:
            self.flush()

    def _write(self, data) -> None:
        view = memoryview(data).cast("B")
        while view:
            view = view[self.file.write(view) :]

    def flush(self) -> None:
        if self.pos:
            self._write(self.buf[: self.pos])
            self.pos = 0

    def close(self) -> None:
        if not self.file.closed:
            self.flush()
            self.file.close()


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
    """``cheetah3_gym.app.runner.run_flat``'s hooks for a run on the bus: the driven flat env,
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

    @staticmethod
    def _others(sinks):
        def sink(utime: int, channel: str, data: bytes) -> None:
            for s in sinks:
                s(utime, channel, data)

        return sink

    def start(self, env) -> None:
        from cheetah3_gym.app.runner import tap_stack

        self.env = env.unwrapped
        self._sink(0, HEADER_CHANNEL, header(self.spec, self.every))
        logs = [s for s in self.sinks if isinstance(s, LogWriter)][:1]
        others = [s for s in self.sinks if s not in logs]
        sink = None if not others else (others[0] if len(others) == 1 else self._others(others))
        tap_stack(env, ChannelRecorder(env, sink, self.every, log=logs[0] if logs else None))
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
