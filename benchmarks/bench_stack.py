"""Full-stack speed against physics alone on the same motion.

Each case trots the blind stack (Kalman estimator, contact detection, sensor noise on,
4.5 kHz physics) on flat ground through its one boundary (``controller.step`` then
``simulator.step``), after 0.5 s of warm-up. A recording run logs every physics step's
controls; "physics alone" replays them with bare ``mj_step`` from the same state, which
retraces the same trajectory (the final state is checked: ``replay |Δq|``). Stack and
replay are each timed ``--repeats`` times (mean ± std); the ratio is the stack's speed
over physics alone's, in wall time and in this process's CPU time (the latter is less
disturbed by other processes on a shared machine). MPC and QP trot at the same speed (0.5 m/s);
MPC also at 1.0 m/s.

    python benchmarks/bench_stack.py [--seconds 4] [--repeats 3] [--json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cheetah3_gym.controllers.interface import StackCommand  # noqa: E402
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController  # noqa: E402
from cheetah3_gym.plant.simulator import Simulator  # noqa: E402

CASES = (("mpc", 1.0), ("mpc", 0.5), ("qp", 0.5))
WARMUP_TICKS = 500


def stack_run(controller: str, speed: float, seconds: float, record: bool = False, seed: int = 0) -> dict:
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller=controller, gait="trot"))
    reading = sim.reset(seed=seed)
    ctrl.reset(reading)
    command = StackCommand(speed)
    for _ in range(WARMUP_TICKS):
        reading = sim.step(ctrl.step(reading, command).command)
    state = sim.physics_state()
    if record:
        sim.control_log = []
    n = int(round(seconds * sim.config.control_rate))
    c0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(n):
        out = ctrl.step(reading, command)
        reading = sim.step(out.command)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "sim": sim,
        "wall": wall,
        "rtf": seconds / wall,
        "cpu_rtf": seconds / cpu,
        "state": state,
        "controls": sim.control_log if record else None,
        "qpos_end": sim.data.qpos.copy(),
        "diagnostics": out.diagnostics,
        "fell": sim.trunk_touches_ground(),
    }


def replay(model: mujoco.MjModel, state: dict, log: list, cpu: bool = False) -> tuple[float, np.ndarray]:
    """Bare mj_step over a ``Simulator.control_log`` from ``state``: per tick the applied
    forces and surface velocities, per physics step the controls. Returns (simulated s per
    wall s, or per CPU s of this process with ``cpu=True``; final qpos)."""
    d = mujoco.MjData(model)
    for key in ("qpos", "qvel", "act", "qacc_warmstart", "xfrc_applied"):
        getattr(d, key)[:] = state[key]
    d.time = state["time"]
    ctrl, xfrc, surf = d.ctrl, d.xfrc_applied, model.geom_surfacevel
    surf0 = surf.copy()
    step = mujoco.mj_step
    n = 0
    clock = time.process_time if cpu else time.perf_counter
    t0 = clock()
    opt = model.opt
    flags = opt.disableflags
    sensors_off = flags | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    for f, v, controls in log:
        xfrc[:] = f
        surf[:] = v
        last = len(controls) - 1
        for i, u in enumerate(controls):
            ctrl[:] = u
            opt.disableflags = flags if i == last else sensors_off  # sensors once a tick, as the simulator
            step(model, d)
        n += len(controls)
    wall = clock() - t0
    opt.disableflags = flags
    surf[:] = surf0
    return n * model.opt.timestep / wall, d.qpos.copy()


def _ms(x) -> str:
    x = np.asarray(x, dtype=float)
    return f"{x.mean():6.2f} ± {x.std():4.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    stack_run("mpc", 1.0, 0.2)  # load the compiled kernels
    rows = []
    for controller, speed in CASES:
        rec = stack_run(controller, speed, args.seconds, record=True)
        model = rec["sim"].model
        stack, phys, drift, cpu_ratio = [], [], [], []
        for _ in range(args.repeats):
            run = stack_run(controller, speed, args.seconds)
            assert np.array_equal(run["qpos_end"], rec["qpos_end"]), "the stack is not deterministic"
            stack.append(run["rtf"])
            rtf, q = replay(model, rec["state"], rec["controls"])
            phys.append(rtf)
            drift.append(float(np.abs(q - rec["qpos_end"]).max()))
            cpu_ratio.append(run["cpu_rtf"] / replay(model, rec["state"], rec["controls"], cpu=True)[0])
        dg = rec["diagnostics"]
        mpc_t = np.array(dg.mpc_solve_times_s) * 1e3
        qp_t = np.array(dg.qp_solve_times_s) * 1e3
        rows.append(
            {
                "case": f"{controller} trot {speed:.1f} m/s",
                "stack_rtf": stack,
                "physics_rtf": phys,
                "ratio": [s / p for s, p in zip(stack, phys, strict=True)],
                "cpu_time_ratio": cpu_ratio,
                "replay_max_dq": max(drift),
                "fell": rec["fell"],
                "mpc_ms_median": float(np.median(mpc_t)) if mpc_t.size else None,
                "mpc_ms_p99": float(np.percentile(mpc_t, 99)) if mpc_t.size else None,
                "qp_ms_median": float(np.median(qp_t)) if qp_t.size else None,
                "qp_ms_p99": float(np.percentile(qp_t, 99)) if qp_t.size else None,
            }
        )
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(
        f"{args.seconds:g} s of trot after {WARMUP_TICKS / 1000:g} s warm-up, {args.repeats} repeats "
        f"(x real time, mean ± std); physics alone = bare mj_step replaying the stack's controls"
    )
    print(
        f"{'case':18s} {'full stack':>15s} {'physics alone':>15s} {'ratio':>15s} {'CPU-time ratio':>15s} "
        f"{'replay |dq|':>12s} "
        f"{'MPC ms p50/p99':>15s} {'QP ms p50/p99':>15s}"
    )
    for r in rows:
        mpc = f"{r['mpc_ms_median']:.3f}/{r['mpc_ms_p99']:.3f}" if r["mpc_ms_median"] is not None else "-"
        qp = f"{r['qp_ms_median']:.3f}/{r['qp_ms_p99']:.3f}" if r["qp_ms_median"] is not None else "-"
        print(
            f"{r['case']:18s} {_ms(r['stack_rtf']):>15s} {_ms(r['physics_rtf']):>15s} "
            f"{_ms(r['ratio']):>15s} {_ms(r['cpu_time_ratio']):>15s} "
            f"{r['replay_max_dq']:12.1e} {mpc:>15s} {qp:>15s}" + ("  (fell)" if r["fell"] else "")
        )
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
