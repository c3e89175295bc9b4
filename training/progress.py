"""The training progress bar: the environment steps that will really run, steps/s and ETA.

SB3's own ``progress_bar=True`` counts to the ``total_timesteps`` asked of ``learn()``,
but PPO collects whole rollouts of ``n_steps × n_envs`` steps (SAC: ``train_freq ×
n_envs``) and stops at the first rollout boundary at or past the total, so its bar ends
past its end (2,048/2,000). ``end_of_training`` gives the step the run really stops at,
and ``ProgressBar`` counts to it.

One library draws every bar: tqdm, as the evaluations' bars do (``training.environment.
Evaluator``). SB3's bar is ``tqdm.rich``, whose live display redirects ``sys.stderr``
while it runs, so an evaluation bar drawn between two rollouts would be held back or
interleaved with it. With plain tqdm the evaluation's bar takes the line below the
training bar while it runs and, when it closes, its final line stays above the training
bar: the terminal keeps one line per evaluation and one live training bar.
"""

from __future__ import annotations

import math

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit


def rollout_steps(model: BaseAlgorithm) -> int | None:
    """Environment steps (all envs together) between two rollout boundaries of ``model``;
    ``None`` for an off-policy rollout of whole episodes (its length is not known ahead)."""
    if isinstance(model, OnPolicyAlgorithm):
        return int(model.n_steps) * int(model.n_envs)
    if isinstance(model, OffPolicyAlgorithm):
        freq = model.train_freq
        return int(freq.frequency) * int(model.n_envs) if freq.unit == TrainFrequencyUnit.STEP else None
    raise ValueError(f"{type(model).__name__}: expected an on- or off-policy SB3 algorithm")


def end_of_training(model: BaseAlgorithm, timesteps: int) -> int | None:
    """The step at which ``model.learn`` to ``timesteps`` in all stops: the first rollout
    boundary at or after ``timesteps``, counted from ``model.num_timesteps`` (a boundary
    itself: runs start and resume on rollout boundaries); ``None`` where the rollout's
    length is not known ahead (``rollout_steps``)."""
    start = int(model.num_timesteps)
    if timesteps <= start:
        return start
    size = rollout_steps(model)
    if size is None:
        return None
    return start + math.ceil((timesteps - start) / size) * size


class ProgressBar(BaseCallback):
    """A tqdm bar of environment steps from ``model.num_timesteps`` at the start of
    ``learn()`` to ``end`` (``end_of_training``), with steps/s and the time left (``end =
    None``: a count and steps/s, no time left). It is drawn afresh at every rollout start;
    put it before a callback that evaluates there, so that the bar shows the boundary's
    step while the evaluation runs."""

    def __init__(self, end: int | None, desc: str = "training"):
        super().__init__(verbose=0)
        self.end = end
        self.desc = desc
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=self.end,
            initial=int(self.model.num_timesteps),
            desc=self.desc,
            unit="step",
            dynamic_ncols=True,
            leave=True,
        )

    def _on_step(self) -> bool:
        self.bar.update(int(self.model.num_timesteps) - self.bar.n)
        return True

    def _on_rollout_start(self) -> None:
        # Drawn now, not at tqdm's next interval: an evaluation may run at this boundary.
        self.bar.update(int(self.model.num_timesteps) - self.bar.n)
        self.bar.refresh()

    def _on_training_end(self) -> None:
        self.bar.update(int(self.model.num_timesteps) - self.bar.n)
        self.bar.close()
