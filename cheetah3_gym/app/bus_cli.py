"""``cheetah3 plot`` and ``cheetah3 replay`` (a run's LCM log), and ``cheetah3 run``'s bus
options (``--log``, ``--log-every``, ``--lcm``, ``--realtime``).

    cheetah3 run --log run.lcmlog [--log-every N]     an LCM event log of every channel
    cheetah3 run --lcm [URL] [--realtime]             publish live, take commands on
                                                      locomotion_command
    cheetah3 replay run.lcmlog                        re-simulate and compare bit for bit
    cheetah3 replay run.lcmlog --video out.mp4        a video of the logged ground truth
    cheetah3 replay run.lcmlog --speed X [--lcm URL]  play the log onto the bus at X times
                                                      real time
    cheetah3 plot run.lcmlog [--out DIR]              the figures and an index.html
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys

from cheetah3_gym.errors import CommandError


def add_bus_options(g) -> None:
    """``cheetah3 run``'s bus options (``cheetah3_gym.app.bus``)."""
    from cheetah3_gym.app import DEFAULT_URL

    g.add_argument(
        "--log",
        default=None,
        metavar="FILE",
        help="write an LCM event log of every channel (lcm-logplayer, lcm-spy; cheetah3 replay "
        "and cheetah3 plot read it); the folder must exist",
    )
    g.add_argument(
        "--log-every",
        type=_every,
        default=None,
        metavar="N",
        help="the 1 kHz channels every N ticks (default 1; the MPC plan at every solve)",
    )
    g.add_argument(
        "--lcm",
        nargs="?",
        const=DEFAULT_URL,
        default=None,
        metavar="URL",
        help=f"publish every channel live and take commands on locomotion_command (default URL "
        f"{DEFAULT_URL}; memq:// in one process; multicast only with ttl=0)",
    )
    g.add_argument(
        "--realtime",
        action="store_true",
        default=None,
        help="pace the simulation to the wall clock (for live tools)",
    )


def _every(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer")
    return v


def _log_path(path: str) -> str:
    if os.path.isdir(path):
        raise CommandError(f"--log {path!r}: is a folder: expected a file name")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CommandError(f"--log {path!r}: the folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise CommandError(f"--log {path!r}: the folder {folder!r} is not writable")
    return path


def bus_hooks(args, spec):
    """The ``BusHooks`` for ``cheetah3 run``'s bus options (None without them) and a
    function that ends them (closes the log, says what was written). A SIGTERM closes the
    log as the end of the run does."""
    from cheetah3_gym.app import bus

    log, url = getattr(args, "log", None), getattr(args, "lcm", None)
    if args.log_every is not None and log is None and url is None:
        raise CommandError("--log-every without --log or --lcm: give the log with --log FILE")
    if log is None and url is None and not args.realtime:
        return None, lambda: None
    sinks = []
    live = None
    if url is not None:
        try:
            live = bus.LiveBus(url)
        except ValueError as exc:
            raise CommandError(f"--lcm {exc}") from None
        sinks.append(live)
    writer = None
    if log is not None:
        _log_path(log)
        writer = bus.LogWriter(log)
        sinks.append(writer)
    hooks = bus.BusHooks(spec, sinks=sinks, bus=live, every=args.log_every or 1, realtime=bool(args.realtime))
    previous = signal.getsignal(signal.SIGTERM)

    def _terminate(signum, frame):
        raise SystemExit(128 + signum)  # through the run's finally blocks: the log is closed

    if writer is not None:
        signal.signal(signal.SIGTERM, _terminate)

    def finish() -> None:
        if writer is not None:
            writer.close()
            signal.signal(signal.SIGTERM, previous)
            print(f"cheetah3 run: log written to {log} ({writer.events} events)", file=sys.stderr)

    return hooks, finish


# ------------------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    from cheetah3_gym.app import DEFAULT_URL

    rp = subparsers.add_parser(
        "replay",
        help="re-simulate a run's LCM log and check it bit for bit",
        description="Re-simulate the run of an LCM log written by `cheetah3 run --log` (its header's "
        "spec and the logged commands) and compare every event byte for byte (the MPC's wall-clock "
        "solve time left out); say where the two part. Exit 0 when identical, 1 when they part, 2 "
        "for a file that is not such a log (another format or package version). With --video or --speed "
        "(also for an env episode's log) the log is played instead, not re-simulated.",
    )
    rp.add_argument("file", metavar="FILE")
    rp.add_argument("--json", action="store_true", help="print the result as JSON")
    rp.add_argument(
        "--video",
        default=None,
        metavar="OUT.mp4",
        help="write a video of the logged ground truth (the env's renderer, tracking camera, 50 fps)",
    )
    rp.add_argument(
        "--speed",
        type=_speed,
        default=None,
        metavar="X",
        help="play the log's events onto the bus (--lcm URL) at X times real time, as lcm-logplayer",
    )
    rp.add_argument(
        "--lcm",
        default=None,
        metavar="URL",
        help=f"the bus for --speed (default {DEFAULT_URL}; multicast only with ttl=0)",
    )
    rp.set_defaults(handler=handle_replay)
    pp = subparsers.add_parser(
        "plot",
        help="draw the figures of a run's LCM log (PNG files and an index.html)",
        description="Figures of a run's LCM log: estimate against truth, the contact timeline, "
        "planned against realised forces, torques against limits, battery power, the command "
        "against the motion; one PNG each and an index.html.",
    )
    pp.add_argument("file", metavar="FILE")
    pp.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="folder for the figures (default FILE's name without .lcmlog, plus _plots)",
    )
    pp.set_defaults(handler=handle_plot)


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = 0.0
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number (1: real time)")
    return v


def _play(args) -> int:
    """``cheetah3 replay --video`` / ``--speed``: the log played, not re-simulated."""
    from cheetah3_gym.app import DEFAULT_URL, playback
    from cheetah3_gym.app.replay import LogError

    if args.lcm is not None and args.speed is None:
        raise CommandError("--lcm without --speed: give the playback's pace with --speed X (1: real time)")
    if args.video is not None:
        folder = os.path.dirname(os.path.abspath(args.video))
        if os.path.isdir(args.video) or not os.path.isdir(folder):
            raise CommandError(f"--video {args.video!r}: expected a file name in an existing folder")
    try:
        if args.video is not None:
            frames = playback.video(args.file, args.video)
            print(f"cheetah3 replay: {frames} frames written to {args.video}")
        if args.speed is not None:
            url = args.lcm or DEFAULT_URL
            try:
                n = playback.play(args.file, args.speed, url)
            except LogError:
                raise
            except ValueError as exc:
                raise CommandError(f"--lcm {exc}") from None
            print(f"cheetah3 replay: {n} events played on {url} at {args.speed:g}x real time")
    except LogError as exc:
        raise CommandError(str(exc)) from None
    return 0


def handle_replay(args) -> int:
    from cheetah3_gym.app.replay import LogError, replay

    if args.video is not None or args.speed is not None or args.lcm is not None:
        return _play(args)
    try:
        result = replay(args.file)
    except LogError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        import json
        from dataclasses import asdict

        print(json.dumps(asdict(result), indent=2, sort_keys=True))
    else:
        print(f"cheetah3 replay: {result.line()}")
        for note in result.version_notes:
            print(f"  note: {note}")
    return 0 if result.identical else 1


def handle_plot(args) -> int:
    from cheetah3_gym.app.plot import plot_log
    from cheetah3_gym.app.replay import LogError

    out = args.out
    if out is None:
        stem = args.file[: -len(".lcmlog")] if args.file.endswith(".lcmlog") else args.file
        out = stem + "_plots"
    if os.path.exists(out) and not os.path.isdir(out):
        raise CommandError(f"--out {out!r}: is a file: expected a folder")
    try:
        written = plot_log(args.file, out)
    except LogError as exc:
        raise CommandError(str(exc)) from None
    print(f"cheetah3 plot: {len(written) - 1} figures and index.html in {out}")
    return 0
