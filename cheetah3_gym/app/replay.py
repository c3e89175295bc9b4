"""Reading a run's LCM log and replaying it (``cheetah3 replay FILE``).

:func:`read_header` checks that a file is a log of this format and package version (a
:class:`LogError` in one line otherwise); :func:`replay` runs the header's spec again on
the driven flat env with the logged ``locomotion_command`` messages applied at the steps
where they applied, and compares every event it produces against the log's, byte for
byte (the wall-clock fields of ``bus.WALL_CLOCK_FIELDS`` left out): the first event
where the two part is reported with its time, channel and first differing field.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

from cheetah3_gym.app import bus


class LogError(ValueError):
    """A file that is not a log replay can run (its message is one line)."""


def open_log(path: str):
    """``lcm.EventLog`` of ``path`` for reading; :class:`LogError` for a missing file, a
    folder or a file that is not an LCM event log."""
    import lcm

    if not os.path.isfile(path):
        raise LogError(f"{path!r}: no such file (expected an LCM log written by cheetah3 run --log)")
    try:
        return lcm.EventLog(path, "r")
    except (OSError, ValueError, RuntimeError) as exc:
        raise LogError(f"{path!r}: not readable as an LCM event log ({' '.join(str(exc).split())})") from None


def read_header(path: str) -> dict:
    """The header of a cheetah3 log; :class:`LogError` when the file is not an LCM log,
    not a cheetah3 log, of another format, or from another package version."""
    log = open_log(path)
    try:
        event = log.read_next_event()
    except (OSError, ValueError, RuntimeError):
        event = None
    finally:
        log.close()
    if event is None or event.channel != bus.HEADER_CHANNEL:
        raise LogError(
            f"{path!r}: not a cheetah3 log (expected a first event on {bus.HEADER_CHANNEL}, "
            "as cheetah3 run --log writes)"
        )
    try:
        head = json.loads(event.data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise LogError(f"{path!r}: its {bus.HEADER_CHANNEL} event is not JSON") from None
    if not isinstance(head, dict) or head.get("format") != bus.FORMAT:
        got = head.get("format") if isinstance(head, dict) else None
        raise LogError(f"{path!r}: log format {got!r}: expected {bus.FORMAT!r}")
    import cheetah3_gym

    theirs = (head.get("versions") or {}).get("cheetah3-gym")
    if theirs != cheetah3_gym.__version__:
        raise LogError(
            f"{path!r}: written by cheetah3-gym {theirs}, this is {cheetah3_gym.__version__}: a replay "
            "is bit for bit only on the version that wrote the log"
        )
    return head


def read_events(path: str):
    """The events of a log after its header, in order (a truncated last event is skipped)."""
    log = open_log(path)
    try:
        first = True
        for event in log:
            if first:
                first = False
                continue
            yield event
    finally:
        log.close()


def logged_commands(path: str) -> list:
    """``(utime_us, locomotion_command_lcmt)`` of every command the logged run applied."""
    return [
        (e.timestamp, bus.T.locomotion_command_lcmt.decode(e.data))
        for e in read_events(path)
        if e.channel == bus.COMMAND_CHANNEL
    ]


@dataclass
class ReplayResult:
    identical: bool
    events: int
    """Events compared (the header left out)."""
    time_s: float | None = None
    """Where the two parted (simulated time), or None."""
    channel: str | None = None
    field: str | None = None
    detail: str = ""
    version_notes: tuple[str, ...] = ()
    """Versions of the other libraries that differ from the log's (the replay still runs)."""
    truncated: bool = False
    """The log ends before the run did (a killed run): compared up to ``time_s``."""

    def line(self) -> str:
        if self.identical and self.truncated:
            return (
                f"bit-identical: {self.events} events, up to the log's end at t = {self.time_s:.3f} s "
                "(the log stops before the run: a killed run's log)"
            )
        if self.identical:
            return f"bit-identical: {self.events} events"
        return (
            f"parted at t = {self.time_s:.3f} s on {self.channel}"
            + (f" (field {self.field})" if self.field else "")
            + f" after {self.events} identical events{': ' + self.detail if self.detail else ''}"
        )


class _Parted(Exception):
    pass


class _LogEnded(Exception):
    """The log ends before the run (a killed run's log): identical as far as it goes."""


def _comparable(channel: str, data: bytes) -> bytes:
    wall = bus.WALL_CLOCK_FIELDS.get(channel)
    if not wall:
        return data
    msg = bus.CHANNELS[channel].decode(data)
    for name in wall:
        setattr(msg, name, 0.0)
    return msg.encode()


def _first_field(channel: str, a: bytes, b: bytes) -> str | None:
    cls = bus.CHANNELS.get(channel)
    if cls is None:
        return None
    try:
        ma, mb = cls.decode(a), cls.decode(b)
    except ValueError:
        return None
    for name in cls.__slots__:
        if getattr(ma, name) != getattr(mb, name):
            return name
    return None


class _Comparator:
    def __init__(self, events):
        self.events = iter(events)
        self.n = 0

    def __call__(self, utime: int, channel: str, data: bytes) -> None:
        if channel == bus.HEADER_CHANNEL:
            return
        want = next(self.events, None)
        if want is None:
            raise _LogEnded(utime / 1e6)
        if want.channel != channel or want.timestamp != utime:
            raise _Parted(
                min(utime, want.timestamp) / 1e6,
                want.channel,
                None,
                f"the log has {want.channel} at {want.timestamp / 1e6:.4f} s, the replay {channel} "
                f"at {utime / 1e6:.4f} s",
            )
        if _comparable(channel, want.data) != _comparable(channel, data):
            raise _Parted(utime / 1e6, channel, _first_field(channel, want.data, data), "")
        self.n += 1


def replay(path: str) -> ReplayResult:
    """Re-simulate the log's run (its header's spec and logged commands) and compare."""
    from cheetah3_gym.app.runner import run_flat

    head = read_header(path)
    if head.get("spec") is None and isinstance(head.get("task"), dict):
        raise LogError(
            f"{path!r}: a log of an env episode ({head['task'].get('id')}): replay re-simulates the "
            "logs of cheetah3 run only (a policy is not in its log); cheetah3 plot and replay --video read it"
        )
    try:
        spec = bus.spec_from_json(head.get("spec"))
        every = int(head.get("every", 1))
    except (TypeError, ValueError) as exc:
        raise LogError(
            f"{path!r}: its header's run spec does not load ({' '.join(str(exc).split())})"
        ) from None
    mine = bus.versions()
    notes = tuple(
        f"{k} {v} in the log, {mine.get(k)} here"
        for k, v in sorted((head.get("versions") or {}).items())
        if mine.get(k) != v
    )
    comparator = _Comparator(read_events(path))
    hooks = bus.BusHooks(spec, sinks=[comparator], commands=logged_commands(path), every=every)
    try:
        run_flat(spec, hooks=hooks)
    except _LogEnded as ended:
        return ReplayResult(True, comparator.n, ended.args[0], version_notes=notes, truncated=True)
    except _Parted as parted:
        t, channel, field, detail = parted.args
        return ReplayResult(False, comparator.n, t, channel, field, detail, notes)
    rest = next(comparator.events, None)
    if rest is not None:
        return ReplayResult(
            False,
            comparator.n,
            rest.timestamp / 1e6,
            rest.channel,
            None,
            "the log goes on past the end of the replay",
            notes,
        )
    return ReplayResult(True, comparator.n, version_notes=notes)
