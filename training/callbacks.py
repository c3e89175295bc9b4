"""The training callback: episode logs (named reward terms, metrics, protocol score) and the
rollout-boundary hook of ``training.trainer`` (evaluation, checkpoints, env resets)."""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from cheetah3_gym.envs.base import REWARD_TERMS
from cheetah3_gym.training.environment import MULTI, episode_score

#: The columns of ``episodes.csv`` (one row per finished training episode).
EPISODE_FIELDS = ("env_steps", "wall_s", "env", "task", "length", "return", "score", "success", "termination")
_TERM_KEYS = tuple(f"reward_{k}" for k in REWARD_TERMS)


class TrainingCallback(BaseCallback):
    """Per step: sums each env's named reward terms; at an episode's end logs
    ``episode/return_<term>``, ``episode/<metric>`` (numeric episode metrics),
    ``episode/score`` (the protocol's per-episode score; a multi-task run also
    ``episode/<task>/score`` and ``episode/<task>/success``) to TensorBoard and a row to
    ``episodes.csv``. At each rollout start: ``Trainer.on_boundary``."""

    def __init__(self, trainer):
        super().__init__(verbose=0)
        self.trainer = trainer
        self.task_name = None
        self._sums: np.ndarray | None = None
        self._lengths: np.ndarray | None = None

    def clear_episodes(self) -> None:
        n = self.trainer.n_envs
        self._sums = np.zeros((n, len(_TERM_KEYS)))
        self._lengths = np.zeros(n, dtype=int)

    def _on_training_start(self) -> None:
        from cheetah3_gym.training.environment import protocol_task_name

        t = self.trainer
        self.task_name = protocol_task_name(t.task, t.env_kwargs)
        t.do_reset()

    def _on_rollout_start(self) -> None:
        self.trainer.on_boundary()

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        dones = self.locals["dones"]
        sums, lengths = self._sums, self._lengths
        for i, info in enumerate(infos):
            for j, k in enumerate(_TERM_KEYS):
                sums[i, j] += info.get(k, 0.0)
            lengths[i] += 1
            if dones[i]:
                self._finish(i, info)
        return True

    def _finish(self, i: int, info: dict) -> None:
        metrics = info.get("metrics") or {}
        log = self.logger
        for j, k in enumerate(REWARD_TERMS):
            log.record_mean(f"episode/return_{k}", float(self._sums[i, j]))
        for k, v in metrics.items():
            if isinstance(v, (bool, np.bool_, int, float, np.integer, np.floating)) and not k.startswith(
                "return"
            ):
                fv = float(v)
                if math.isfinite(fv):
                    log.record_mean(f"episode/{k}", fv)
        # A multi-task run's episodes carry their own task (``info["task"]``).
        task_name = info.get("task", self.task_name)
        score = episode_score(task_name, metrics) if metrics else math.nan
        log.record_mean("episode/score", score)
        if self.task_name == MULTI:
            log.record_mean(f"episode/{task_name}/score", score)
            log.record_mean(f"episode/{task_name}/success", float(bool(metrics.get("success", False))))
        t = self.trainer
        t._append(
            "episodes.csv",
            EPISODE_FIELDS,
            {
                "env_steps": int(self.num_timesteps),
                "wall_s": round(t.wall_s(), 3),
                "env": i,
                "task": task_name,
                "length": int(self._lengths[i]),
                "return": float(self._sums[i].sum()),
                "score": score,
                "success": int(bool(metrics.get("success", False))),
                "termination": metrics.get("termination", ""),
            },
        )
        self._sums[i] = 0.0
        self._lengths[i] = 0
