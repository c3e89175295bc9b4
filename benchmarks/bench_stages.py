"""Per-stage cost of one 1 kHz tick of the full trot stack (MPC or balance QP), µs per tick.

Runs the blind stack (Kalman estimator, contact detection, sensor noise on) trotting at
1.0 m/s (MPC) or 0.5 m/s (balance QP, as in bench_stack.py) and times each stage by wrapping
it with a timer; ``controller glue`` and ``simulator glue`` are what the tick costs outside
the named stages. The wrappers add
their own cost (printed as ``timer overhead`` per call, included in the stage times); the
unwrapped tick is timed in a separate run of the same motion and printed as the total.
Stages that the code does not have are left out.

    python benchmarks/bench_stages.py [--seconds 3] [--repeats 3] [--controller mpc|qp]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import cheetah3_gym.controllers.locomotion as locmod  # noqa: E402
import cheetah3_gym.plant.simulator as simmod  # noqa: E402
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController  # noqa: E402
from cheetah3_gym.plant.simulator import Simulator  # noqa: E402

_perf = time.perf_counter


class _Timer:
    def __init__(self):
        self.total = {}

    def wrap(self, label, fn):
        tot = self.total
        tot.setdefault(label, 0.0)

        def timed(*a, **k):
            t0 = _perf()
            r = fn(*a, **k)
            tot[label] += _perf() - t0
            return r

        return timed


def _patch(obj, name, label, timer, undo):
    if obj is None or not hasattr(obj, name):
        return
    orig = getattr(obj, name)
    setattr(obj, name, timer.wrap(label, orig))
    if isinstance(obj, type(time)):  # a module: put the original back after the run
        undo.append((obj, name, orig))


def _controller_stages(ctrl):
    """(owner, attribute, label) of the stages inside the controller tick."""
    kin = getattr(ctrl, "kin", None)
    return [
        (kin, "forward", "leg kinematics"),
        (locmod, "leg_forward", "leg kinematics"),
        (locmod, "contact_point_measurements", "contact-point measurements"),
        (locmod, "_slip_guard", "slip guard"),
        (ctrl.estimator, "update", "state estimator (eq. 19-23)"),
        (ctrl.estimator, "update_trusted", "state estimator (eq. 19-23)"),
        (locmod, "_sense_kernel", "kinematics + trust + slip guard + estimator (eq. 19-23), compiled"),
        (ctrl.estimator, "finish_fused", "state estimate (recoveries, the estimate record)"),
        (locmod, "estimate_foot_forces", "foot forces (J^-T tau)"),
        (ctrl.contact, "update_from_scheduler", "contact fusion"),
        (ctrl.contact, "update_trusted", "contact fusion"),
        (locmod, "_contact_kernel", "feet + forces + contact fusion + gait clock + events, compiled"),
        (locmod, "_sense_contact_kernel", "stages 2-4 in one call (the two above fused), compiled"),
        (locmod, "_mpc_walk_kernel", "MPC walking tick between solves (stages 2-9), compiled"),
        (locmod, "_mpc_tick_kernel", "command filter + plan row + leg stage, compiled"),
        (ctrl.gait, "step", "gait scheduler"),
        (locmod, "fit_ground_plane_trusted", "ground plane (eq. 16-17)"),
        (ctrl.command_filter, "update", "command filter"),
        (ctrl.command_filter, "update_trusted", "command filter"),
        (ctrl.command_filter, "update_tick", "command filter"),
        (ctrl.command_filter, "trajectory", "MPC reference trajectory"),
        (ctrl.gait, "contact_table", "MPC contact table"),
        (ctrl, "_solve_mpc", "MPC solve (30 Hz)"),
        (getattr(ctrl, "_polygon", None), "update", "support polygon (eq. 10-15)"),
        (ctrl.balance, "compute_trusted", "balance QP (eq. 2-4, OSQP)"),
        (ctrl.balance, "tick_forces", "support polygon + balance QP (eq. 10-15, 2-4), compiled"),
        (getattr(ctrl, "dyn", None), "update", "leg dynamics (eq. 7: M, C qd + G, Lambda)"),
        (locmod, "leg_commands_kernel", "swing + leg commands kernel"),
        (locmod, "tick_commands_kernel", "forces + leg dynamics (eq. 7) + swing + leg commands, compiled"),
    ]


SPEEDS = {"mpc": 1.0, "qp": 0.5}


def _run(seconds, timed, controller="mpc", seed=0):
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller=controller, gait="trot"))
    reading = sim.reset(seed=seed)
    ctrl.reset(reading)
    timer = _Timer()
    undo = []
    if timed:
        for mpc in list(ctrl._mpcs.values()):
            _patch(mpc, "solve", "MPC solve (30 Hz)", timer, undo)
        for owner, name, label in _controller_stages(ctrl):
            _patch(owner, name, label, timer, undo)
        _patch(simmod, "leg_kernel", "leg kernel (4.5 kHz)", timer, undo)
        _patch(simmod, "_physics_steps", "leg kernel + mj_step, compiled (4-5 per tick)", timer, undo)
        _patch(mujoco, "mj_step", "mj_step (4-5 per tick)", timer, undo)
        _patch(sim, "_update_reading", "sensors", timer, undo)
        _patch(sim, "_check_divergence", "divergence check", timer, undo)
        _patch(simmod, "_sense_and_check", "sensors + divergence check, compiled", timer, undo)
    n = int(seconds * 1000)
    t_ctrl = t_sim = 0.0
    boundary = hasattr(locmod, "StackCommand")
    if boundary:
        command = locmod.StackCommand(SPEEDS[controller])
    else:  # the controller before its one boundary (for a before/after table)
        ctrl.set_command(SPEEDS[controller])
    for _ in range(n):
        t0 = _perf()
        leg = ctrl.step(reading, command).command if boundary else ctrl.step(reading)
        t1 = _perf()
        reading = sim.step(leg)
        t2 = _perf()
        t_ctrl += t1 - t0
        t_sim += t2 - t1
    for obj, name, orig in reversed(undo):
        setattr(obj, name, orig)
    return {k: v / n * 1e6 for k, v in timer.total.items()}, t_ctrl / n * 1e6, t_sim / n * 1e6


def _overhead_us() -> float:
    t = _Timer()
    f = t.wrap("x", lambda: None)
    n = 200000
    t0 = _perf()
    for _ in range(n):
        f()
    t1 = _perf()
    for _ in range(n):
        (lambda: None)()
    t2 = _perf()
    return ((t1 - t0) - (t2 - t1)) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controller", choices=sorted(SPEEDS), default="mpc")
    args = ap.parse_args()
    _run(0.3, False, args.controller)  # compile / warm up
    stages, totals = [], []
    for _ in range(args.repeats):
        stages.append(_run(args.seconds, True, args.controller))
        _, c, s = _run(args.seconds, False, args.controller)
        totals.append((c, s))
    over = _overhead_us()
    sim_labels = (
        "leg kernel (4.5 kHz)",
        "mj_step (4-5 per tick)",
        "sensors",
        "divergence check",
        "leg kernel + mj_step, compiled (4-5 per tick)",
        "sensors + divergence check, compiled",
    )
    labels = list(stages[0][0])
    ctrl_tot = np.array([t[0] for t in totals])
    sim_tot = np.array([t[1] for t in totals])
    print(
        f"per-stage cost of one tick, {args.controller.upper()} trot {SPEEDS[args.controller]:.1f} m/s, "
        f"{args.seconds:g} s x {args.repeats} repeats "
        f"(mean ± std, µs per tick; timer overhead {over:.2f} µs per wrapped call)"
    )
    for group, total_arr, own in (
        ("controller", ctrl_tot, [lb for lb in labels if lb not in sim_labels]),
        ("simulator", sim_tot, [lb for lb in labels if lb in sim_labels]),
    ):
        print(f"  {group}: {total_arr.mean():7.1f} ± {total_arr.std():5.1f}  (unwrapped run)")
        named = 0.0
        for lb in own:
            v = np.array([s[0][lb] for s in stages])
            named += v.mean()
            print(f"    {lb:38s} {v.mean():7.1f} ± {v.std():5.1f}")
        wrapped_total = np.mean([s[1] if group == "controller" else s[2] for s in stages])
        print(f"    {'glue (the rest, wrapped run)':38s} {wrapped_total - named:7.1f}")
    print(
        f"  tick total: {(ctrl_tot + sim_tot).mean():7.1f} µs  ->  "
        f"{1e3 / (ctrl_tot + sim_tot).mean():5.2f} x real time"
    )


if __name__ == "__main__":
    main()
