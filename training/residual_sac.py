"""SAC for residuals: warm-up actions come from the policy, not from the action space.

SB3's SAC acts uniformly at random in the action space for its first ``learning_starts``
steps. For a residual that is a full-scale random correction on every leg, which throws
the robot over and fills the replay buffer with falls the reference controller never
makes. ``ResidualSAC`` acts with its (zero-mean, small-noise) initial policy instead, so
warm-up samples the neighbourhood of the reference controller; updates still start after
``learning_starts`` steps.
"""

from __future__ import annotations

from stable_baselines3 import SAC


class ResidualSAC(SAC):
    """``SAC`` whose warm-up actions come from the current policy (module docstring)."""

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        return super()._sample_action(0, action_noise, n_envs)
