"""Environments for training and evaluation, and the link to the score protocol.

* ``EnvFactory``: a picklable constructor of one task environment (``envs.runner.
  make_task_env``, so the time limit follows the task's own duration) wrapped in SB3's
  ``Monitor`` (``--task multi``: a ``training.multitask.MultiTaskEnv``); the vector env of
  ``training.vecenv`` calls it in each worker process or Ray actor.
* ``protocol_task_name``: the score protocol's task name of a training task
  (``treadmill``, ``stairs``, ``rope_pull``, ``rope_pull_stairs``).
* ``evaluation_env_kwargs``: the keywords of the protocol's own environment for that task
  (its kwargs and policy rate), with the residual and controller keywords of the run:
  evaluation always runs on the env the policy is scored on, whatever it was trained on.
* ``evaluate``: deterministic episodes on given seeds in parallel worker processes, each
  scored with the protocol's per-episode score (``scores.scoring.episode_score``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cheetah3_gym.files import jsonable

#: Controller keywords of the base env that a submission's ``env_kwargs`` may carry.
CONTROLLER_KEYWORDS = ("controller", "gait", "estimator", "contact_detection", "knees")
#: Training task (command-line name) → Gymnasium id (``multi``: ``training.multitask``).
ENV_IDS = {
    "treadmill": "Cheetah3/Treadmill-v0",
    "stairs": "Cheetah3/Stairs-v0",
    "rope-pull": "Cheetah3/RopePull-v0",
    "multi": "cheetah3_gym.training.multitask:MultiTaskEnv",
}
#: The training task whose episodes are drawn across every task of a protocol.
MULTI = "multi"


def _tuples(kwargs: dict) -> dict:
    """TOML lists → tuples (the envs take ranges and schedules as sequences)."""
    return {
        k: (tuple(v) if isinstance(v, list) else (_tuples(v) if isinstance(v, dict) else v))
        for k, v in kwargs.items()
    }


@dataclass(frozen=True)
class EnvFactory:
    """Builds one task environment (picklable, for the env workers of ``training.vecenv``)."""

    task: str
    kwargs: dict
    max_episode_steps: int | None = None
    monitor: bool = True

    def __call__(self):
        if self.task == MULTI:
            from cheetah3_gym.training.multitask import MultiTaskEnv

            env = MultiTaskEnv(max_episode_steps=self.max_episode_steps, **_tuples(self.kwargs))
        else:
            from cheetah3_gym.envs.runner import make_task_env

            kw = _tuples(self.kwargs)
            env, _ = make_task_env(self.task, max_episode_steps=self.max_episode_steps, **kw)
        if self.monitor:
            from stable_baselines3.common.monitor import Monitor

            env = Monitor(env)
        return env


def protocol_task_name(task: str, env_kwargs: dict) -> str:
    """The score protocol's name of a training task (``multi``: its episodes' own, in
    ``info["task"]``)."""
    if task == MULTI:
        return MULTI
    if task == "rope-pull":
        return "rope_pull_stairs" if env_kwargs.get("terrain", "flat") == "stairs" else "rope_pull"
    if task not in ("treadmill", "stairs"):
        raise ValueError(f"task = {task!r}: expected one of {sorted(ENV_IDS)}")
    return task


def protocol_task(protocol: str, task_name: str):
    """The task record of a protocol (``scores.protocol.load_protocol``)."""
    from cheetah3_gym.scores.protocol import load_protocol

    proto = load_protocol(protocol)
    for t in proto.tasks:
        if t.name == task_name:
            return proto, t
    raise ValueError(
        f"protocol {protocol!r} has no task {task_name!r}: it has {[t.name for t in proto.tasks]}"
    )


def protocol_seeds(protocols: tuple[str, ...] | None = None) -> set[int]:
    """Every scoring seed of the given protocols (default: every shipped one; evaluation
    seeds must avoid them)."""
    from cheetah3_gym.scores.protocol import available_protocols, load_protocol

    out: set[int] = set()
    for name in available_protocols() if protocols is None else protocols:
        for t in load_protocol(name).tasks:
            out.update(int(s) for s in t.seeds)
    return out


def submission_env_kwargs(env_kwargs: dict) -> dict:
    """The controller keywords of a run (what a submission's sidecar carries)."""
    return {k: env_kwargs[k] for k in CONTROLLER_KEYWORDS if k in env_kwargs}


def evaluation_env_kwargs(task: str, env_kwargs: dict, protocol: str) -> tuple[str, dict]:
    """(task name, keywords) of the protocol's environment for this training task, with the
    run's residual, residual scale and controller keywords."""
    name = protocol_task_name(task, env_kwargs)
    proto, t = protocol_task(protocol, name)
    if t.env_id != ENV_IDS[task]:
        raise ValueError(f"protocol {protocol!r} task {name!r} runs {t.env_id}, not {ENV_IDS[task]}")
    entry = submission_env_kwargs(env_kwargs)
    entry["residual"] = env_kwargs["residual"]
    entry["residual_scale"] = float(env_kwargs.get("residual_scale", 1.0))
    kw = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in t.env_kwargs(entry, proto.policy_rate).items()
    }
    return name, kw


def evaluation_tasks(task: str, env_kwargs: dict, protocol: str) -> tuple[list[str], dict]:
    """(protocol task names, keywords of the evaluation env) for a training task: one task
    and the protocol's own env for it (``evaluation_env_kwargs``); for ``multi`` the tasks the
    run draws from and a ``MultiTaskEnv`` of the protocol (which builds each task's env with
    the protocol's keywords, and appends the task's one-hot where the run observes it)."""
    if task != MULTI:
        name, kw = evaluation_env_kwargs(task, env_kwargs, protocol)
        return [name], kw
    from cheetah3_gym.scores.protocol import load_protocol

    names = list(env_kwargs.get("tasks") or [t.name for t in load_protocol(protocol).tasks])
    kw = submission_env_kwargs(env_kwargs)
    kw["residual"] = env_kwargs["residual"]
    kw["residual_scale"] = float(env_kwargs.get("residual_scale", 1.0))
    kw["protocol"] = protocol
    kw["tasks"] = names
    if env_kwargs.get("observe_task"):
        kw["observe_task"] = True
    return names, kw


def episode_score(task_name: str, metrics: dict) -> float:
    """The protocol's per-episode score."""
    from cheetah3_gym.scores.scoring import episode_score as score

    return float(score(task_name, metrics))


class Evaluator:
    """Deterministic evaluation episodes on fixed seeds, in ``n_workers`` processes (one:
    in this process).

    ``task_names``: the protocol tasks to evaluate; with more than one, ``task`` is
    ``multi`` and every seed is run on every task (``MultiTaskEnv``'s ``options={"task":
    ...}``), so ``len(seeds) × len(task_names)`` episodes in all. ``act(obs_batch) ->
    actions`` maps raw observations to actions (the trainer passes the policy behind the
    run's current observation normalisation; ``None`` runs the reference controller: zero
    residual). ``run(act, label=...)`` shows a progress bar of finished episodes on stderr
    unless ``progress=False``."""

    def __init__(
        self,
        task: str,
        task_names: str | list[str],
        kwargs: dict,
        seeds: list[int],
        n_workers: int,
        max_episode_steps: int | None = None,
        *,
        progress: bool = False,
    ):
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        self.task_names = [task_names] if isinstance(task_names, str) else list(task_names)
        self.task_name = self.task_names[0]
        self.multi = task == MULTI
        self.seeds = [int(s) for s in seeds]
        self.jobs = [(name, s) for name in self.task_names for s in self.seeds]
        self.kwargs = kwargs
        self.progress = progress
        n = max(1, min(n_workers, len(self.jobs)))
        factory = EnvFactory(task, kwargs, max_episode_steps, monitor=False)
        if n > 1:
            from cheetah3_gym.processes import worker_environment

            with worker_environment():  # one BLAS thread per worker (the workers start here)
                self.venv = SubprocVecEnv([factory] * n)
        else:
            self.venv = DummyVecEnv([factory])
        self.action_dim = int(np.prod(self.venv.action_space.shape))

    def _reset(self, i: int, job: tuple[str, int]):
        name, seed = job
        kw = {"options": {"task": name}} if self.multi else {}
        return self.venv.env_method("reset", seed=seed, indices=[i], **kw)[0][0]

    def run(self, act: Callable[[np.ndarray], np.ndarray] | None, label: str = "evaluation") -> list[dict]:
        venv = self.venv
        n = venv.num_envs
        queue = list(self.jobs)
        current: list[tuple[str, int] | None] = [None] * n
        obs = np.zeros((n,) + venv.observation_space.shape)
        for i in range(n):
            if queue:
                current[i] = queue.pop(0)
                obs[i] = self._reset(i, current[i])
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(self.jobs), desc=label, unit="episode", leave=True, dynamic_ncols=True)
        records = []
        try:
            while any(c is not None for c in current):
                actions = (
                    np.zeros((n, self.action_dim), dtype=np.float32)
                    if act is None
                    else np.asarray(act(obs), dtype=np.float32)
                )
                # Idle workers (no episode left) step too but their results are ignored.
                new_obs, _, dones, infos = venv.step(actions)
                for i in range(n):
                    if current[i] is None or not dones[i]:
                        continue
                    name, seed = current[i]
                    metrics = infos[i].get("metrics") or {}
                    rec = {"task": name, "seed": seed}
                    rec.update({k: jsonable(v) for k, v in metrics.items()})
                    rec["score"] = episode_score(name, metrics)
                    records.append(rec)
                    if bar is not None:
                        bar.update(1)
                    if queue:
                        current[i] = queue.pop(0)
                        new_obs[i] = self._reset(i, current[i])
                    else:
                        current[i] = None
                obs = new_obs
        finally:
            if bar is not None:
                bar.close()
        order = {name: k for k, name in enumerate(self.task_names)}
        records.sort(key=lambda r: (order[r["task"]], r["seed"]))
        return records

    def close(self) -> None:
        self.venv.close()
