"""SAC for residuals: warm-up actions from the policy, and a critic warm-up.

Two changes to stable-baselines3's SAC, both about starting as the reference controller:

* SB3's SAC acts uniformly at random in the action space for its first
  ``learning_starts`` steps. For a residual that is a full-scale random correction on
  every leg, which throws the robot over and fills the replay buffer with falls the
  reference controller never makes. ``ResidualSAC`` acts with its (zero-mean,
  small-noise) initial policy instead, so warm-up samples the neighbourhood of the
  reference; updates still start after ``learning_starts`` steps.
* ``actor_delay``: for the first ``actor_delay`` gradient updates only the critics learn
  (the actor's and the entropy coefficient's learning rates are held at 0). An actor
  that follows the gradient of an untrained critic walks its mean away from zero at
  random, and the reference controller has little margin for that; with the delay the
  critic first learns the value of the reference-like initial policy.

Two more, the fixes that ``training/RESULTS.md`` names after the first SAC run, whose actor
followed the critic's gradient to mean corrections of |a| ≈ 0.6 (15–30 N per leg) and fell:

* ``action_penalty`` (w ≥ 0): every stored transition's reward is lowered by
  w · mean_i(a_i²) over the action's components (the scaled action in [-1, 1], so the
  same w means the same thing in every residual mode). The penalty enters the replay
  buffer, so the critics learn it and the actor's gradient pays for a large residual;
  the env's own reward, and what ``Monitor`` logs, are unchanged.
* ``actor_lr_scale`` (0 < s ≤ 1): the actor's learning rate is s times the schedule's,
  the critics' and the entropy coefficient's stay at the schedule's. A smaller actor step
  lets the critics track the policy they are judging.
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3 import SAC


class ResidualSAC(SAC):
    """``SAC`` with policy warm-up actions and a critic warm-up (module docstring)."""

    def __init__(
        self, *args, actor_delay: int = 0, action_penalty: float = 0.0, actor_lr_scale: float = 1.0, **kwargs
    ):
        if isinstance(actor_delay, bool) or not isinstance(actor_delay, int) or actor_delay < 0:
            raise ValueError(f"actor_delay = {actor_delay!r}: expected an int >= 0 (gradient updates)")
        if (
            isinstance(action_penalty, bool)
            or not isinstance(action_penalty, int | float)
            or not math.isfinite(action_penalty)
            or action_penalty < 0
        ):
            raise ValueError(f"action_penalty = {action_penalty!r}: expected a finite number >= 0")
        if (
            isinstance(actor_lr_scale, bool)
            or not isinstance(actor_lr_scale, int | float)
            or not 0 < actor_lr_scale <= 1
        ):
            raise ValueError(f"actor_lr_scale = {actor_lr_scale!r}: expected a number in (0, 1]")
        self.actor_delay = actor_delay
        self.action_penalty = float(action_penalty)
        self.actor_lr_scale = float(actor_lr_scale)
        super().__init__(*args, **kwargs)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        return super()._sample_action(0, action_noise, n_envs)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.action_penalty:
            # The row just written (the buffer's write position has moved past it).
            row = (replay_buffer.pos - 1) % replay_buffer.buffer_size
            replay_buffer.rewards[row] -= self.action_penalty * np.mean(np.square(buffer_action), axis=1)

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        if self._n_updates < self.actor_delay:
            for opt in (self.actor.optimizer, self.ent_coef_optimizer):
                if opt is not None:
                    for group in opt.param_groups:
                        group["lr"] = 0.0
        elif self.actor_lr_scale != 1.0:
            for group in self.actor.optimizer.param_groups:
                group["lr"] *= self.actor_lr_scale
