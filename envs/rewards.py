"""Reward terms of the Cheetah 3 tasks: small ``_reward_*`` functions, one per named term,
returned in ``info["reward_<name>"]``; the reward is their sum, in the order of
``envs.constants.REWARD_TERMS`` (``tests/envs/test_env_api.py`` holds it).

* ``tracking``: ``w · exp(−|v_xy − v_cmd|² / σ_v²) · Δt``, true horizontal velocity in the
  heading frame of the true yaw (relative to the belt on the treadmill);
* ``yaw_tracking``: ``w · exp(−(ψ̇ − ψ̇_cmd)² / σ_ψ²) · Δt``;
* ``survival``: ``w · Δt`` while not fallen;
* ``energy``: ``−w · ΔE``, battery energy of the motors over the step, J;
* ``progress``: task progress (stairs: forward distance gained toward the platform, m);
* ``fall``: ``−w`` once, on a fall or a diverged simulation;
* ``success``: ``+w`` once, on the task's success (stairs: standing on the platform).

The task terms (``progress``, ``success``) come from the task (``_task_rewards``).
Weights are :class:`RewardWeights` (keyword ``reward_weights``: a ``RewardWeights`` or a
dict of its fields).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from cheetah3_gym.envs.constants import REWARD_TERMS

__all__ = ["REWARD_TERMS", "RewardWeights", "reward_terms", "reward_weights_from", "total_reward"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms. Our choices (in the spirit of MuJoCo Playground's
    locomotion tasks): per-second terms are multiplied by the step's Δt, so the return does
    not depend on the policy rate."""

    tracking: float = 1.0
    """per s at perfect velocity tracking."""
    tracking_sigma: float = 0.25
    """m/s: the velocity error at which the tracking term falls to 1/e."""
    yaw_tracking: float = 0.5
    """per s at perfect yaw-rate tracking."""
    yaw_sigma: float = 0.5
    """rad/s."""
    survival: float = 0.5
    """per s alive."""
    energy: float = 0.002
    """per J of battery energy: a CoT of 0.5 at 1 m/s (≈ 220 W) costs ≈ 0.44 per s."""
    progress: float = 2.0
    """per m of task progress."""
    fall: float = 10.0
    """once, on a fall or divergence (subtracted)."""
    success: float = 10.0
    """once, on task success."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ValueError(f"RewardWeights.{f.name} = {v!r}: expected a finite number >= 0")
        for name in ("tracking_sigma", "yaw_sigma"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RewardWeights.{name} = {getattr(self, name)!r}: expected a number > 0")


def reward_weights_from(value) -> RewardWeights:
    """The ``reward_weights`` keyword as ``RewardWeights``: ``None`` (the defaults), a
    ``RewardWeights``, or a dict of some of its fields; ``ValueError`` naming bad keys or
    values."""
    if value is None:
        return RewardWeights()
    if isinstance(value, RewardWeights):
        return value
    if isinstance(value, dict):
        names = {f.name for f in fields(RewardWeights)}
        bad = sorted(set(value) - names, key=repr)
        if bad:
            raise ValueError(f"reward_weights keys {bad}: expected names from {sorted(names)}")
        try:
            return replace(RewardWeights(), **value)
        except ValueError as exc:
            raise ValueError(f"reward_weights = {value!r}: {exc}") from None
    raise ValueError(f"reward_weights = {value!r}: expected a RewardWeights or a dict")


def _reward_tracking(w: RewardWeights, vx: float, vy: float, cmd, dt: float) -> float:
    err2 = (vx - cmd[0]) ** 2 + (vy - cmd[1]) ** 2
    return w.tracking * math.exp(-err2 / w.tracking_sigma**2) * dt


def _reward_yaw_tracking(w: RewardWeights, yaw_rate: float, cmd, dt: float) -> float:
    return w.yaw_tracking * math.exp(-((yaw_rate - cmd[2]) ** 2) / w.yaw_sigma**2) * dt


def _reward_survival(w: RewardWeights, dt: float) -> float:
    return w.survival * dt


def _reward_energy(w: RewardWeights, energy_j: float) -> float:
    return -w.energy * energy_j


def _reward_fall(w: RewardWeights) -> float:
    return -w.fall


def reward_terms(
    w: RewardWeights,
    dt: float,
    planar_velocity: tuple[float, float, float] | None,
    command,
    energy_j: float,
    ended_badly: bool,
    task_terms: dict[str, float],
) -> dict[str, float]:
    """Every named term of one step (module docstring), zero where it does not apply:
    ``planar_velocity`` (vx, vy in the true heading frame, m/s, and yaw rate, rad/s;
    ``None`` on a diverged simulation, where tracking is not scored), the step's
    ``command`` (vx, vy, yaw rate), its battery energy ``energy_j`` (J), whether it
    ended in a fall or a divergence, and the task's own terms."""
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    if planar_velocity is not None:
        vx, vy, wz = planar_velocity
        terms["tracking"] = _reward_tracking(w, vx, vy, command, dt)
        terms["yaw_tracking"] = _reward_yaw_tracking(w, wz, command, dt)
    if not ended_badly:
        terms["survival"] = _reward_survival(w, dt)
    terms["energy"] = _reward_energy(w, energy_j)
    if ended_badly:
        terms["fall"] = _reward_fall(w)
    terms.update(task_terms)
    return terms


def total_reward(terms: dict[str, float]) -> float:
    """The reward: the sum of the named terms, in ``REWARD_TERMS`` order."""
    reward = 0.0
    for k in REWARD_TERMS:
        reward += terms[k]
    return reward
