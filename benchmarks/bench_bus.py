"""Cost of the robot's bus: a flat trot run with and without an LCM log, in one process.

The same run (``RunSpec(duration=S)``, MPC trot at 1 m/s) is timed alternately without
a log, with a full-rate log (every channel at 1 kHz) and with ``--log-every 10``,
``--reps`` times each after one untimed warm-up; the ratios are the median wall time (and
this process's CPU time, less sensitive to other jobs on a shared machine) with the log
over the median without. The log's size per simulated second and its events per second are
read from the files. ``--kill`` also starts ``cheetah3 run --duration 10 --log`` in a child
process, kills it with SIGKILL after ``--kill-after`` s of wall time, and reads and replays
what it left.

Run: python benchmarks/bench_bus.py [--duration 3] [--reps 3] [--kill] [--json]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from cheetah3_gym.app import bus  # noqa: E402
from cheetah3_gym.app.replay import read_events, replay  # noqa: E402
from cheetah3_gym.app.runner import RunSpec, run_flat  # noqa: E402

_RECORDER = {"s": 0.0}
_call = bus.ChannelRecorder.__call__


def _recorder_timed(self, reading, out):
    t0 = time.perf_counter()
    _call(self, reading, out)
    _RECORDER["s"] += time.perf_counter() - t0


bus.ChannelRecorder.__call__ = _recorder_timed  # the time spent in the recorder itself


def _timed(spec, path=None, every=1) -> tuple[float, float]:
    """Wall and CPU seconds of one run (CPU time: this process's, less sensitive to other
    jobs on a shared machine); ``_RECORDER["s"]``: the wall seconds spent in the channel
    recorder (encoding and writing the log) during it."""
    _RECORDER["s"] = 0.0
    writer = None if path is None else bus.LogWriter(path)
    hooks = None if writer is None else bus.BusHooks(spec, sinks=[writer], every=every)
    t0, c0 = time.perf_counter(), time.process_time()
    run_flat(spec, hooks=hooks)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if writer is not None:
        writer.close()
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--kill", action="store_true")
    ap.add_argument("--kill-after", type=float, default=8.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    spec = RunSpec(duration=args.duration, seed=0)
    tmp = tempfile.mkdtemp(prefix="bench_bus_")
    full, tenth = os.path.join(tmp, "full.lcmlog"), os.path.join(tmp, "every10.lcmlog")
    # Warm-up (compiles, caches) past the stand: a trot's ticks with at most one foot down
    # give the encoder contiguous contact arrays, a second specialisation.
    _timed(RunSpec(duration=1.5, seed=0), full)
    walls = {"none": [], "full": [], "every10": []}
    shares = []  # recorder seconds in the full-rate run / wall seconds of the run without
    cpus = {"none": [], "full": [], "every10": []}
    for _ in range(args.reps):
        for key, path, every in (("none", None, 1), ("full", full, 1), ("every10", tenth, 10)):
            wall, cpu = _timed(spec, path, every)
            if key == "full":
                shares.append(_RECORDER["s"] / walls["none"][-1])
            walls[key].append(wall)
            cpus[key].append(cpu)
    med = {k: statistics.median(v) for k, v in walls.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpus.items()}
    out = {
        "duration_s": args.duration,
        "reps": args.reps,
        "wall_s": walls,
        "ratio_full": med["full"] / med["none"],
        "ratio_every10": med["every10"] / med["none"],
        "cpu_s": cpus,
        "cpu_ratio_full": med_cpu["full"] / med_cpu["none"],
        "cpu_ratio_every10": med_cpu["every10"] / med_cpu["none"],
        "recorder_share_full": statistics.median(shares),
        "full_bytes_per_sim_s": os.path.getsize(full) / args.duration,
        "every10_bytes_per_sim_s": os.path.getsize(tenth) / args.duration,
        "full_events_per_sim_s": sum(1 for _ in read_events(full)) / args.duration,
    }
    if args.kill:
        path = os.path.join(tmp, "killed.lcmlog")
        child = subprocess.Popen(
            [sys.executable, "-m", "cheetah3_gym.app.cli", "run", "--duration", "10", "--log", path],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(args.kill_after)
        child.send_signal(signal.SIGKILL)
        child.wait()
        result = replay(path)
        out["killed"] = {
            "log_bytes": os.path.getsize(path),
            "identical": result.identical,
            "truncated": result.truncated,
            "read_to_s": result.time_s,
            "line": result.line(),
        }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"flat trot, {args.duration:g} s, median of {args.reps} (wall s): {med}")
    print(
        f"  full-rate log: {out['ratio_full']:.3f} x the run without; "
        f"every 10 ticks: {out['ratio_every10']:.3f} x (CPU time: {out['cpu_ratio_full']:.3f} x, "
        f"{out['cpu_ratio_every10']:.3f} x); time in the recorder at full rate: "
        f"{out['recorder_share_full']:.3f} of the run without"
    )
    print(
        f"  log size: {out['full_bytes_per_sim_s'] / 1e6:.2f} MB per simulated s at full rate "
        f"({out['full_events_per_sim_s']:.0f} events/s), {out['every10_bytes_per_sim_s'] / 1e6:.3f} MB with "
        "--log-every 10"
    )
    if args.kill:
        print(f"  killed after {args.kill_after:g} s: {out['killed']['line']}")


if __name__ == "__main__":
    main()
