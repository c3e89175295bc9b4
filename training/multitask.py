"""Multi-task training: one environment whose episodes are drawn across a protocol's tasks.

``MultiTaskEnv(protocol="v1", residual="footholds")`` holds one environment per task of the
protocol, each built with the protocol's own keywords for that task (its full command
ranges: the treadmill's whole speed sweep, the stairs, rope pulls on flat ground and on the
stairs) and the policy rate the protocol scores at, plus the run's residual, residual scale,
controller keywords and reward weights. Every ``reset`` draws the task of the next episode
from the environment's own random generator (seeded by ``reset(seed=...)``), so a seed
fixes both the task and the episode.

By default task identity is **not observed**. The observation is the task environment's own
(the same proprioceptive layout on every task): a submission is scored as one policy on
every task of a protocol, with the protocol's observation and nothing else, so a policy
trained here never gets a task id that it would lack on the leaderboard. The task is only
written into ``info["task"]`` (for logging and the protocol's per-episode score).

``observe_task=True`` appends the task as a one-hot (``envs.wrappers.TaskObservation``):
every task env is wrapped with ``TaskObservation(i, n)``, ``i`` the task's index in the
protocol's task list and ``n`` the protocol's number of tasks (not the drawn subset's), so
the observation is the one a protocol with ``observe_task`` (``v2``) gives the policy when
it is scored. Without a task signal every multi-task recipe tried paid on rope pulls on the
stairs what it gained on the treadmill and the stairs (``training/RESULTS.md``); a policy
trained this way is scored on such a protocol only (its observation is longer than v1's).

``reset(seed=s, options={"task": name})`` runs the protocol episode of seed ``s`` on task
``name`` exactly as the score does (the evaluation uses this); without the option the task
is drawn with probabilities ``task_weights`` (default: uniform over episodes).

``task_keywords={"treadmill": {"speeds": (2.0, 2.5)}}`` is a training curriculum: those
keywords replace the protocol's for that task's training episodes (here the treadmill's hard
end, where the reference falls, instead of its whole 0.5-2.5 m/s sweep). Evaluation never
takes them: the trainer's evaluation env is built from the protocol's keywords alone
(``training.environment.evaluation_tasks``), so a curriculum changes what is trained on,
never what is scored.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

#: The protocol's task name → the command-line task ``envs.runner.make_task_env`` builds.
CLI_TASK = {
    "treadmill": "treadmill",
    "stairs": "stairs",
    "rope_pull": "rope-pull",
    "rope_pull_stairs": "rope-pull",
}
#: Keywords of the training table that ``MultiTaskEnv`` passes to every task environment.
SHARED_KEYWORDS = (
    "residual",
    "residual_scale",
    "controller",
    "gait",
    "estimator",
    "contact_detection",
    "knees",
    "reward_weights",
)


def _tuples(value):
    if isinstance(value, list):
        return tuple(value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


class MultiTaskEnv(gym.Env):
    """Episodes drawn across the tasks of a protocol (module docstring).

    ``tasks``: the protocol task names to draw from (default all of them);
    ``task_weights``: their draw probabilities (default uniform); ``max_episode_steps``:
    a time limit for every task (default: each task's own); ``observe_task``: append the
    task's one-hot in the protocol's task order to the observation; ``task_keywords``: per
    task, keywords that replace the protocol's in that task's env (a training curriculum;
    module docstring)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        protocol: str = "v1",
        *,
        tasks: tuple[str, ...] | list[str] | None = None,
        task_weights: tuple[float, ...] | list[float] | None = None,
        max_episode_steps: int | None = None,
        observe_task: bool = False,
        task_keywords: dict[str, dict] | None = None,
        **shared: Any,
    ):
        from cheetah3_gym.envs.runner import make_task_env
        from cheetah3_gym.envs.wrappers import TaskObservation
        from cheetah3_gym.scores.protocol import load_protocol

        bad = sorted(set(shared) - set(SHARED_KEYWORDS))
        if bad:
            raise ValueError(
                f"MultiTaskEnv: unknown keyword(s) {bad}: expected names from {sorted(SHARED_KEYWORDS)} "
                "(each task's own keywords are the protocol's)"
            )
        if "residual" not in shared or shared["residual"] is None:
            raise ValueError("MultiTaskEnv: residual = None: expected a residual mode (the policy's action)")
        if not isinstance(observe_task, bool):
            raise ValueError(f"MultiTaskEnv: observe_task = {observe_task!r}: expected True or False")
        proto = load_protocol(protocol)
        by_name = {t.name: t for t in proto.tasks}
        names = list(by_name) if tasks is None else list(tasks)
        unknown = [n for n in names if n not in by_name]
        if unknown or not names:
            raise ValueError(f"tasks = {tasks!r}: expected a non-empty subset of {list(by_name)}")
        if task_weights is None:
            weights = np.full(len(names), 1.0 / len(names))
        else:
            w = np.asarray(task_weights, dtype=float)
            if w.shape != (len(names),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ValueError(
                    f"task_weights = {task_weights!r}: expected {len(names)} non-negative weights, not all 0"
                )
            weights = w / w.sum()
        task_keywords = dict(task_keywords or {})
        stray = sorted(set(task_keywords) - set(names))
        if stray:
            raise ValueError(f"task_keywords names {stray}: expected tasks from {names}")
        for name, extra in task_keywords.items():
            if not isinstance(extra, dict) or not extra:
                raise ValueError(
                    f"task_keywords[{name!r}] = {extra!r}: expected a non-empty table of the task's "
                    "env keywords"
                )
            clash = sorted(set(extra) & {*SHARED_KEYWORDS, "policy_rate"})
            if clash:
                raise ValueError(
                    f"task_keywords[{name!r}] sets {clash}: the residual, controller and policy rate "
                    "are the run's, the same on every task (a curriculum changes the task, not the "
                    "policy's interface)"
                )
        self.protocol = protocol
        self.task_names = tuple(names)
        self.task_weights = weights
        self.observe_task = observe_task
        order = list(by_name)
        shared = _tuples(dict(shared))
        reward_weights = shared.pop("reward_weights", None)
        entry = {k: v for k, v in shared.items()}
        self.envs: list[gym.Env] = []
        self.task_kwargs: dict[str, dict] = {}
        for name in names:
            kw = dict(by_name[name].env_kwargs(entry, proto.policy_rate))
            kw.update(_tuples(task_keywords.get(name, {})))
            if reward_weights:
                kw["reward_weights"] = reward_weights
            env, _ = make_task_env(CLI_TASK[name], max_episode_steps=max_episode_steps, **kw)
            if observe_task:
                env = TaskObservation(env, order.index(name), len(order))
            self.envs.append(env)
            self.task_kwargs[name] = kw
        first = self.envs[0]
        for name, env in zip(names, self.envs, strict=True):
            if env.observation_space != first.observation_space or env.action_space != first.action_space:
                raise ValueError(
                    f"task {name!r}: observation {env.observation_space} / action {env.action_space} differ "
                    f"from {names[0]!r}'s ({first.observation_space} / {first.action_space})"
                )
        self.observation_space = first.observation_space
        self.action_space = first.action_space
        self.current = 0

    @property
    def task(self) -> str:
        """The task of the running episode."""
        return self.task_names[self.current]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        name = options.pop("task", None)
        if name is not None:
            if name not in self.task_names:
                raise ValueError(f"options['task'] = {name!r}: expected one of {list(self.task_names)}")
            self.current = self.task_names.index(name)
            inner_seed = seed
        else:
            self.current = int(self.np_random.choice(len(self.task_names), p=self.task_weights))
            inner_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs, info = self.envs[self.current].reset(seed=inner_seed, options=options or None)
        info["task"] = self.task
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.envs[self.current].step(action)
        info["task"] = self.task
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        for env in self.envs:
            env.close()
