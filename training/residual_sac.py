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
"""

from __future__ import annotations

from stable_baselines3 import SAC


class ResidualSAC(SAC):
    """``SAC`` with policy warm-up actions and a critic warm-up (module docstring)."""

    def __init__(self, *args, actor_delay: int = 0, **kwargs):
        if isinstance(actor_delay, bool) or not isinstance(actor_delay, int) or actor_delay < 0:
            raise ValueError(f"actor_delay = {actor_delay!r}: expected an int >= 0 (gradient updates)")
        self.actor_delay = actor_delay
        super().__init__(*args, **kwargs)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        return super()._sample_action(0, action_noise, n_envs)

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        if self._n_updates < self.actor_delay:
            for opt in (self.actor.optimizer, self.ent_coef_optimizer):
                if opt is not None:
                    for group in opt.param_groups:
                        group["lr"] = 0.0
