"""Run the reference controller on a task for several seeds (``cheetah3 run --task ...``).

``run_task("stairs", episodes=10, seed=0, rise=0.15)`` makes the task's environment with
``residual=None`` (the reference policy), runs seeds ``seed, seed + 1, …`` to the end of
their episodes (termination, or the time limit of ``episode_duration_s``), and returns a
JSON-ready dict:

* ``success_rate``: the fraction of successful episodes;
* the mean over episodes of every numeric metric, under its own name (NaNs skipped; a
  metric that is NaN in every episode is left out); a boolean metric gives, as
  ``<name>_rate``, the fraction of episodes where it holds (``fell_rate``,
  ``diverged_rate``);
* ``episodes``: one record per episode (``seed`` and every metric of ``info["metrics"]``,
  NaN written as ``None``; ``perception``: the stack's estimator and contact detector
  against the simulator's truth, ``cheetah3_gym.plant.perception``); ``perception``: its means
  over the episodes;
* ``task``, ``env_id``, ``settings`` (every keyword of the task with the value the
  environment ran with: the ones given and the defaults), ``max_episode_steps`` (the
  time limit), ``wall_s``.

``video`` writes an mp4 of the first episode (the tracking camera, one frame per
environment step).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cheetah3_gym.files import jsonable

#: Task names of the command line → Gymnasium ids.
TASKS: dict[str, str] = {
    "treadmill": "Cheetah3/Treadmill-v0",
    "stairs": "Cheetah3/Stairs-v0",
    "rope-pull": "Cheetah3/RopePull-v0",
    "flat": "Cheetah3/Flat-v0",
}


def make_task_env(
    task: str, *, render_mode: str | None = None, max_episode_steps: int | None = None, **env_kwargs: Any
):
    """``(env, env_id)``: the task's environment (its registered class) wrapped in
    ``TimeLimit`` and ``EpisodeMetricsInfo`` as registration does, with the time limit taken
    from the environment's own ``episode_duration_s`` and policy rate (so a changed
    schedule, climb or rate keeps a matching limit) unless ``max_episode_steps`` is given."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import cheetah3_gym.registration  # noqa: F401  (registers the ids)
    from cheetah3_gym.envs.wrappers import EpisodeMetricsInfo, nominal_episode_steps

    if task not in TASKS:
        raise ValueError(f"task = {task!r}: expected one of {sorted(TASKS)}")
    env_id = TASKS[task]
    base = load_env_creator(gym.spec(env_id).entry_point)(render_mode=render_mode, **env_kwargs)
    steps = max_episode_steps or nominal_episode_steps(base)
    return EpisodeMetricsInfo(gym.wrappers.TimeLimit(base, steps)), env_id


def _mean(values: list) -> float | None:
    """Mean of the finite numbers among ``values`` (None when there are none)."""
    vals = [
        float(v)
        for v in values
        if isinstance(v, (int, float, np.integer, np.floating))
        and not isinstance(v, (bool, np.bool_))
        and math.isfinite(float(v))
    ]
    return float(np.mean(vals)) if vals else None


def _plain(value: Any) -> bool:
    if value is None or isinstance(value, (bool, int, float, str, np.integer, np.floating)):
        return True
    return isinstance(value, tuple) and all(_plain(v) for v in value)


def task_settings(env, given: dict[str, Any]) -> dict[str, Any]:
    """Every keyword of ``env``'s task with the value it runs with (JSON-ready): the given
    value; else the environment's attribute of that name where that is plain data
    (defaults that depend on other keywords, such as a rope pull's ``strength`` per
    terrain, resolve this way); else, for a ``None`` default, its geometry's (a rope
    pull's staircase); else the signature's default."""
    import inspect

    base = env.unwrapped
    defaults: dict[str, Any] = {}
    for klass in reversed(type(base).__mro__):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.kind == p.KEYWORD_ONLY:
                defaults[p.name] = p.default
    out: dict[str, Any] = {}
    geometry = getattr(base, "geometry", None)
    for name in sorted(defaults):
        if name in given:
            value = given[name]
        elif _plain(getattr(base, name, [])):
            value = getattr(base, name)
        elif defaults[name] is None and geometry is not None and _plain(getattr(geometry, name, [])):
            value = getattr(geometry, name)
        else:
            value = defaults[name]
        out[name] = jsonable(value)
    return out


def run_task(
    task: str,
    episodes: int = 1,
    seed: int = 0,
    controller: str = "mpc",
    gait: str = "trot",
    estimator: str = "kalman",
    knees: str = "forward",
    video: str | None = None,
    *,
    max_episode_steps: int | None = None,
    progress: bool = False,
    warm_up: Callable[[Any, int], Any] | None = None,
    **task_kwargs: Any,
) -> dict:
    """Run the reference controller on ``task`` for ``episodes`` seeds (module docstring).

    ``task_kwargs`` go to the environment (task keywords such as ``rise=0.15`` and common
    ones such as ``contact_detection=False``); bad names or values raise ``ValueError``.
    ``max_episode_steps`` overrides the time limit (default: the task's
    ``episode_duration_s`` at its policy rate). ``warm_up(env, seed)``, when given, runs
    once before the first episode (the command line compiles the numba kernels there, so
    that ``wall_s`` measures the runs); every episode starts with its own ``reset``."""
    from cheetah3_gym.envs.observers import record_perception

    if task not in TASKS:
        raise ValueError(f"task = {task!r}: expected one of {sorted(TASKS)}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: expected an int >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: expected a non-negative int")
    if max_episode_steps is not None and (
        not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps = {max_episode_steps!r}: expected an int >= 1 or None")
    settings = dict(controller=controller, gait=gait, estimator=estimator, knees=knees, **task_kwargs)
    if "residual" in settings and settings["residual"] is not None:
        raise ValueError(
            f"residual = {settings['residual']!r}: run_task runs the reference controller "
            "alone (residual=None)"
        )
    t0 = time.perf_counter()
    env, env_id = make_task_env(
        task, render_mode="rgb_array" if video else None, max_episode_steps=max_episode_steps, **settings
    )
    resolved = task_settings(env, settings)
    limit = getattr(env.env, "_max_episode_steps", None)
    records = []
    try:
        if warm_up is not None:
            warm_up(env.unwrapped, int(seed))
        for i in range(episodes):
            ep_seed = int(seed) + i
            writer = _open_video(video, env.unwrapped.metadata["render_fps"]) if (video and i == 0) else None
            env.reset(seed=ep_seed)
            perception = record_perception(env, settle_s=env.unwrapped.stand_s + 1.0)
            if writer is not None:
                writer.append_data(env.render())
            info: dict = {}
            while True:
                _, _, terminated, truncated, info = env.step(None)
                if writer is not None:
                    writer.append_data(env.render())
                if terminated or truncated:
                    break
            if writer is not None:
                writer.close()
            metrics = info.get("metrics") or env.unwrapped.episode_metrics()
            record = {"seed": ep_seed}
            record.update({k: jsonable(v) for k, v in metrics.items()})
            env.unwrapped.remove_tick_observer()
            record["perception"] = {k: jsonable(v) for k, v in perception.finish().items()}
            records.append(record)
            if progress:
                import sys

                print(
                    f"  {task} seed {ep_seed}: success={record['success']} "
                    f"termination={record['termination']} t={record['duration_s']:.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        env.close()
    out: dict[str, Any] = {
        "task": task,
        "env_id": env_id,
        "settings": resolved,
        "max_episode_steps": limit,
        "n_episodes": len(records),
        "seed": int(seed),
    }
    out["success_rate"] = float(np.mean([bool(r["success"]) for r in records]))
    for k in records[0]:
        if k in ("seed", "termination", "success"):
            continue
        values = [r.get(k) for r in records]
        if all(isinstance(v, (bool, np.bool_)) for v in values):
            out[f"{k}_rate"] = float(np.mean([bool(v) for v in values]))
            continue
        m = _mean(values)
        if m is not None:
            out[k] = m
    out["perception"] = {
        k: _mean([r["perception"].get(k) for r in records]) for k in records[0]["perception"]
    }
    out["episodes"] = records
    out["wall_s"] = time.perf_counter() - t0
    return out


def _open_video(path: str, fps: float):
    import imageio.v2 as imageio

    return imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=8)
