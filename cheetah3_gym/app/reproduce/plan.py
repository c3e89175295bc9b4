"""The plan (every job of a report: a key, an experiment's name and its keyword arguments)
and the pool that runs it."""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from cheetah3_gym.app.reproduce.experiments import EXPERIMENTS
from cheetah3_gym.app.reproduce.settings import (
    FIG6B_POSES,
    KICK_TRACK_SPEED,
    RAMP_END_S,
    Settings,
    transition_speed,
)


def ladder_jobs(ladders: dict, seeds: int, hold_s: float) -> list[tuple[str, str, dict]]:
    """Top-speed protocol: every rung of every gait's ladder on seeds 0..seeds-1, held
    ``hold_s`` after the stand and ramp; the steady speed is measured from 1 s after the
    ramp (or half the hold, if shorter)."""
    return [
        (
            f"ladder/{gait}/{v}/{seed}",
            "exp_flat",
            dict(
                gait=gait,
                speed=v,
                seed=seed,
                settle_s=RAMP_END_S + min(1.0, 0.5 * hold_s),
                duration=RAMP_END_S + hold_s,
            ),
        )
        for gait, speeds in ladders.items()
        for v in speeds
        for seed in range(seeds)
    ]


def plan(s: Settings) -> list[tuple[str, str, dict]]:
    """(key, experiment function name, keyword arguments) of every job."""
    jobs: list[tuple[str, str, dict]] = []
    for label, speeds in s.fig5.items():
        gait, controller = label.rsplit("-", 1)
        for v in speeds:
            jobs.append(
                (
                    f"fig5/{label}/{v}",
                    "exp_flat",
                    dict(
                        controller=controller,
                        gait=gait,
                        speed=v,
                        seed=0,
                        settle_s=s.settle_s,
                        duration=s.settle_s + s.fig5_points_s + 0.05,
                    ),
                )
            )
    jobs += ladder_jobs(s.ladders, s.seeds, s.hold_s)
    hold = RAMP_END_S + s.hold_s
    # The commands and the transitions settle for 3 s; the smoke report's for its own
    # shorter settle_s (0.2 s past the ramp, as its Fig. 5 runs).
    settle = min(3.0, s.settle_s)
    cmd_duration = max(hold, settle + 0.5)
    jobs.append(
        (
            "command/lateral",
            "exp_flat",
            dict(gait="trot", lateral=1.0, settle_s=settle, duration=cmd_duration),
        )
    )
    jobs.append(
        (
            "command/yaw",
            "exp_flat",
            dict(gait="trot", yaw_rate=math.pi, settle_s=settle, duration=cmd_duration),
        )
    )
    kick_at = 6.0 if s.name != "smoke" else 2.5  # s; the smoke test's push right after the ramp
    kicks = (
        ("stand-300", "stand", 0.0, 300.0, 0.0),
        ("trot-1.0-200", "trot", 1.0, 200.0, 0.0),
        ("trot-1.0-300", "trot", 1.0, 300.0, 0.0),
        ("trot-1.0-300-tracked", "trot", 1.0, 300.0, KICK_TRACK_SPEED),
        ("trot-1.5-400-tracked", "trot", 1.5, 400.0, KICK_TRACK_SPEED),
    )
    if s.name == "smoke":
        # One case of each kind (standing, trotting, trotting tracked); the other two push
        # sizes are the same experiment (the quick and full plans run them).
        kicks = tuple(k for k in kicks if k[0] in ("stand-300", "trot-1.0-300", "trot-1.0-300-tracked"))
    for label, gait, v, push, track in kicks:
        for seed in range(s.seeds):
            push_time = kick_at + 0.137 * seed  # a different gait phase per seed
            jobs.append(
                (
                    f"kick/{label}/{seed}",
                    "exp_flat",
                    dict(
                        gait=gait,
                        speed=v,
                        seed=seed,
                        push_n=push,
                        push_time=push_time,
                        settle_s=3.0,
                        duration=push_time + (3.0 if s.name != "smoke" else 0.5),
                        walking_push_speed=track,
                    ),
                )
            )
    for g1 in s.transition_gaits:
        for g2 in s.transition_gaits:
            v = transition_speed(g1, g2) if g1 != g2 else None
            if v is None:
                continue
            t_switch = settle + s.transition_s
            jobs.append(
                (
                    f"transition/{g1}/{g2}",
                    "exp_flat",
                    dict(
                        gait=g1,
                        speed=v,
                        gait_schedule=((t_switch, g2),),
                        settle_s=settle,
                        duration=t_switch + s.transition_s,
                        watch_from=t_switch,
                    ),
                )
            )
    for h in s.stance_heights:
        for v in s.stance_speeds:
            jobs.append(
                (
                    f"stance-height/{h}/{v}",
                    "exp_flat",
                    dict(
                        gait="trot",
                        speed=v,
                        height=h,
                        settle_s=s.settle_s,
                        duration=s.settle_s + s.fig5_points_s,
                    ),
                )
            )
    jobs.append(
        (
            "power/stand",
            "exp_flat",
            dict(gait="stand", settle_s=s.settle_s, duration=s.settle_s + s.fig5_points_s),
        )
    )
    f = s.frames
    jobs.append(
        (
            "posture/knees-backward",
            "exp_flat",
            dict(
                gait="trot",
                speed=1.0,
                knees="backward",
                settle_s=2.5,
                duration=4.0 if s.name != "smoke" else 3.2,
                frames_at=(3.0, 3.15) if f else (),
            ),
        )
    )
    jobs.append(
        (
            "posture/yaw",
            "exp_flat",
            dict(
                gait="stand",
                yaw_rate=0.4,
                settle_s=2.5,
                duration=3.0 if s.name != "smoke" else 2.6,
                frames_at=((2.5,) if s.name == "smoke" else (2.99,)) if f else (),
            ),
        )
    )
    # Fig. 6b/6c: standing manoeuvres on the balance QP (controllers.limb).
    from cheetah3_gym.controllers.limb import LEG_ABOVE_BODY_DURATIONS

    # Started at 2.5 s and the leg held 2 s after (exp_stand's defaults); the smoke report's
    # at 1.5 s, the leg held 1 s (its tracking, tilt and return the same within 0.1 mrad and
    # 0.06°, measured).
    smoke = s.name == "smoke"
    start = 1.5 if smoke else 2.5
    wp_t = start + 1.0 + np.cumsum(LEG_ABOVE_BODY_DURATIONS)  # start + CoM shift + each waypoint
    jobs.append(
        (
            "posture/legs-above",
            "exp_stand",
            dict(
                limb=True,
                **(dict(start=start, hold_s=1.0) if smoke else {}),
                frames_at=tuple(float(t) for t in wp_t[1:5]) if f else (),
            ),
        )
    )
    for name, pose in FIG6B_POSES.items():
        jobs.append(
            (
                f"posture/{name}",
                "exp_stand",
                dict(
                    pose=pose,
                    **(dict(start=start) if smoke else {}),
                    hold_s=0.5 if smoke else 2.0,
                    frames_at=(start + 2.5,) if f else (),
                ),
            )
        )
    for seed in range(s.stairs_seeds):
        jobs.append(
            (
                f"stairs/{seed}",
                "exp_task",
                dict(
                    task="stairs",
                    seed=seed,
                    max_steps=s.task_max_steps,
                    frames_every_s=2.0 if (f and seed == 0) else 0.0,
                ),
            )
        )
    for seed in range(s.rope_seeds):
        jobs.append(
            (
                f"rope-stairs/{seed}",
                "exp_task",
                dict(task="rope-pull", terrain="stairs", seed=seed, max_steps=s.task_max_steps),
            )
        )
    return jobs


def run_job(job: tuple[str, str, dict]) -> tuple[str, dict]:
    """Run one job of the plan: (key, result), the result with the job's seconds as ``wall_s``."""
    key, fn, kw = job
    t0 = time.perf_counter()
    out = EXPERIMENTS[fn](**kw)
    out["wall_s"] = time.perf_counter() - t0
    return key, out


def run_all(s: Settings, workers: int = 1, progress: bool = True) -> dict:
    """Run every job of ``plan(s)`` (in ``workers`` processes) and return {key: result}, in
    the plan's order, and ``_wall_s``."""
    jobs = plan(s)
    results: dict = {}
    t0 = time.perf_counter()
    bar = _Progress(len(jobs), enabled=progress)
    if workers <= 1:
        for job in jobs:
            key, out = run_job(job)
            results[key] = out
            bar.update(key)
    else:
        # Fresh worker processes (spawn), not forks: a fork of a process that has rendered
        # (an OpenGL context) can hang in the child.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(run_job, job) for job in jobs]
            for fut in as_completed(futures):
                key, out = fut.result()
                results[key] = out
                bar.update(key)
    bar.close()
    results = {key: results[key] for key, _, _ in jobs}  # plan order, however the workers finish
    results["_wall_s"] = time.perf_counter() - t0
    return results


class _Progress:
    """A one-line progress bar on stderr (jobs done / total, elapsed, last job)."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.done, self.enabled = total, 0, enabled
        self.t0 = time.perf_counter()
        self.update("")

    def update(self, key: str) -> None:
        if key:
            self.done += 1
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        el = time.perf_counter() - self.t0
        print(
            f"\r  [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} jobs, "
            f"{el:5.0f} s  {key[:40]:40s}",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)
