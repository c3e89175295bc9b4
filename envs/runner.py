"""Run the reference controller on a task for several seeds (``cheetah3 run --task ...``).

``run_task("stairs", episodes=10, seed=0, rise=0.15)`` makes the task's environment with
``residual=None`` (the reference policy), runs seeds ``seed, seed + 1, …`` to the end of
their episodes (termination, or the time limit of ``episode_duration_s``), and returns a
JSON-ready dict:

* ``success_rate``: the fraction of successful episodes;
* the mean over episodes of every numeric metric, under its own name (booleans as the
  fraction of episodes where they hold, NaNs skipped);
* ``episodes``: one record per episode (``seed`` and every metric of ``info["metrics"]``);
* ``task``, ``env_id``, ``settings`` (the keywords given to the environment),
  ``wall_s``.

``video`` writes an mp4 of the first episode (the tracking camera, one frame per
environment step).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

#: Task names of the command line → Gymnasium ids.
TASKS: dict[str, str] = {
    "treadmill": "Cheetah3/Treadmill-v0",
    "stairs": "Cheetah3/Stairs-v0",
    "rope-pull": "Cheetah3/RopePull-v0",
    "flat": "Cheetah3/Flat-v0",
}


def make_task_env(task: str, *, render_mode: str | None = None, max_episode_steps: int | None = None,
                  **env_kwargs: Any):
    """``(env, env_id)``: the task's environment (its registered class) wrapped in
    ``TimeLimit`` and ``EpisodeMetricsInfo`` as registration does, with the time limit taken
    from the environment's own ``episode_duration_s`` and policy rate (so a changed
    schedule, climb or rate keeps a matching limit) unless ``max_episode_steps`` is given."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import cheetah3_gym.registration  # noqa: F401  (registers the ids)
    from envs.wrappers import EpisodeMetricsInfo

    if task not in TASKS:
        raise ValueError(f"task = {task!r}: expected one of {sorted(TASKS)}")
    env_id = TASKS[task]
    base = load_env_creator(gym.spec(env_id).entry_point)(render_mode=render_mode, **env_kwargs)
    steps = max_episode_steps or int(math.ceil(base.episode_duration_s * base.policy_rate - 1e-9))
    return EpisodeMetricsInfo(gym.wrappers.TimeLimit(base, steps)), env_id


def _mean(values: list) -> float | None:
    vals = []
    for v in values:
        if isinstance(v, (bool, np.bool_)):
            vals.append(float(v))
        elif isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(float(v)):
            vals.append(float(v))
    return float(np.mean(vals)) if vals else None


def _jsonable(value: Any) -> Any:
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        value = float(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    return value


def run_task(task: str, episodes: int = 1, seed: int = 0, controller: str = "mpc", gait: str = "trot",
             estimator: str = "kalman", knees: str = "forward", video: str | None = None, *,
             max_episode_steps: int | None = None, progress: bool = False, **task_kwargs: Any) -> dict:
    """Run the reference controller on ``task`` for ``episodes`` seeds (module docstring).

    ``task_kwargs`` go to the environment (task keywords such as ``rise=0.15`` and common
    ones such as ``contact_detection=False``); bad names or values raise ``ValueError``.
    ``max_episode_steps`` overrides the time limit (default: the task's
    ``episode_duration_s`` at its policy rate)."""
    if task not in TASKS:
        raise ValueError(f"task = {task!r}: expected one of {sorted(TASKS)}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: expected an int >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: expected a non-negative int")
    if max_episode_steps is not None and (not isinstance(max_episode_steps, (int, np.integer))
                                          or max_episode_steps < 1):
        raise ValueError(f"max_episode_steps = {max_episode_steps!r}: expected an int >= 1 or None")
    settings = dict(controller=controller, gait=gait, estimator=estimator, knees=knees, **task_kwargs)
    if "residual" in settings and settings["residual"] is not None:
        raise ValueError(f"residual = {settings['residual']!r}: run_task runs the reference controller "
                         "alone (residual=None)")
    t0 = time.perf_counter()
    env, env_id = make_task_env(task, render_mode="rgb_array" if video else None,
                                max_episode_steps=max_episode_steps, **settings)
    records = []
    try:
        for i in range(episodes):
            ep_seed = int(seed) + i
            writer = _open_video(video, env.unwrapped.metadata["render_fps"]) if (video and i == 0) else None
            env.reset(seed=ep_seed)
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
            record.update({k: _jsonable(v) for k, v in metrics.items()})
            records.append(record)
            if progress:
                import sys

                print(f"  {task} seed {ep_seed}: success={record['success']} "
                      f"termination={record['termination']} t={record['duration_s']:.1f} s",
                      file=sys.stderr, flush=True)
    finally:
        env.close()
    out: dict[str, Any] = {"task": task, "env_id": env_id,
                           "settings": {k: _jsonable(v) if not isinstance(v, (tuple, list)) else list(v)
                                        for k, v in settings.items()},
                           "n_episodes": len(records), "seed": int(seed)}
    out["success_rate"] = float(np.mean([bool(r["success"]) for r in records]))
    keys = [k for k in records[0] if k not in ("seed", "termination")]
    for k in keys:
        m = _mean([r.get(k) for r in records])
        if m is not None and k != "success":
            out[k] = m
    out["episodes"] = records
    out["wall_s"] = time.perf_counter() - t0
    return out


def _open_video(path: str, fps: float):
    import imageio.v2 as imageio

    return imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=8)
