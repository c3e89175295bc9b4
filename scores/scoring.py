"""Per-episode task scores in [0, 100], computed from an episode's ``info["metrics"]``.

Every task's score has the same shape:

    score = W · success + (100 − W) · Σ_i w_i q_i · (1 if success else ½ · progress)

with ``success`` the env's own success flag (0 or 1), quality terms ``q_i`` in [0, 1] with
weights ``w_i`` summing to 1, and ``progress`` in [0, 1] how far a failed episode got. A
fall or leaving the task's area therefore scores at most half of the quality points times
the progress made, and a diverged simulation (``metrics["diverged"]``) or a policy that
produced a non-finite action (``metrics["policy_failure"]``, set by the evaluator) scores 0.
Success weighs most (W = 50 or 60), the quality terms reward what each task is about, and
energy (cost of transport, CoT) enters every task. The reference controller scores about
80–85 on every task: the scores leave room above it (faster, more precise, cheaper), and
the constants are fixed per protocol version (a change is a new protocol version).

Metrics that are missing or not finite (``None`` in JSON, NaN) count as the worst value of
their term. ``episode_score(task_name, metrics)`` dispatches on the task names of
``scores.protocol.TASK_NAMES``; each task's function documents its terms.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

TREADMILL_TRACKING_SIGMA_MPS = 0.3
"""m/s: belt-relative velocity RMSE at which the treadmill's tracking term is 1/e."""
TREADMILL_OFFSET_M = 1.0
"""m: the largest drift from the start counted (half the belt's width)."""
ROPE_TRACKING_SIGMA_MPS = 0.3
COT_WORST = {"treadmill": 3.0, "stairs": 10.0, "rope_pull": 6.0, "rope_pull_stairs": 10.0}
"""CoT at which the energy term reaches 0, per task (the reference spends about half:
treadmill 1.5, stairs 4.8, rope pulls 2.8, rope pulls on stairs 5.4)."""
CLIMB_SPEED_BEST_MPS = 0.5
"""m/s: mean speed from the start to the platform (time to success) that earns the full
speed term on the stairs (the reference climbs at about 0.2 m/s)."""
MIN_COURSE_DISTANCE_M = 1.0
"""m: shorter paths earn no course term on the rope pulls (standing still is not on course)."""


def _num(metrics: Mapping[str, Any], key: str) -> float:
    v = metrics.get(key)
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(float(v)):
        return float(v)
    return float("nan")


def _clip01(x: float) -> float:
    """x clipped to [0, 1]; NaN → 0 (a missing metric earns nothing)."""
    if not math.isfinite(x):
        return 0.0
    return min(1.0, max(0.0, x))


def _energy_term(task: str, metrics: Mapping[str, Any]) -> float:
    return _clip01(1.0 - _num(metrics, "cot") / COT_WORST[task])


def _gaussian(err: float, sigma: float) -> float:
    """exp(−(err/σ)²); a non-finite or huge error earns nothing (no overflow)."""
    if not math.isfinite(err):
        return 0.0
    z = abs(err / sigma)
    return math.exp(-(z * z)) if z < 40.0 else 0.0


def _combine(
    metrics: Mapping[str, Any], success_weight: float, terms: dict[str, tuple[float, float]], progress: float
) -> float:
    if bool(metrics.get("diverged")) or metrics.get("policy_failure"):
        return 0.0
    success = bool(metrics.get("success"))
    quality = sum(w * _clip01(q) for w, q in terms.values())
    factor = 1.0 if success else 0.5 * _clip01(progress)
    score = success_weight * float(success) + (100.0 - success_weight) * quality * factor
    return float(min(100.0, max(0.0, score)))


def score_treadmill(metrics: Mapping[str, Any]) -> float:
    """``treadmill`` (``Cheetah3/Treadmill-v0``): W = 50 for staying on the belt, upright,
    to the end of the speed sweep.

    ==========  ======  ==========================================================
    term        weight  q
    ==========  ======  ==========================================================
    tracking    0.5     exp(−(velocity_rmse_mps / 0.3)²), belt-relative velocity
                        error after settling (reference ≈ 0.2 m/s → 0.64)
    centring    0.2     1 − max_offset_m / 1.0 m (drift from the start point)
    energy      0.3     1 − cot / 3 (reference ≈ 1.5)
    ==========  ======  ==========================================================

    progress of a failed episode: the fraction of the schedule's speed holds it reached
    (``speed_error_at_<v>`` finite)."""
    holds = [k for k in metrics if k.startswith("speed_error_at_")]
    reached = sum(1 for k in holds if math.isfinite(_num(metrics, k)))
    progress = reached / len(holds) if holds else 0.0
    terms = {
        "tracking": (0.5, _gaussian(_num(metrics, "velocity_rmse_mps"), TREADMILL_TRACKING_SIGMA_MPS)),
        "centring": (0.2, 1.0 - _num(metrics, "max_offset_m") / TREADMILL_OFFSET_M),
        "energy": (0.3, _energy_term("treadmill", metrics)),
    }
    return _combine(metrics, 50.0, terms, progress)


def _climb_score(task: str, metrics: Mapping[str, Any]) -> float:
    platform_x = _num(metrics, "platform_x_m")
    progress = _num(metrics, "max_x_m") / platform_x if platform_x > 0 else float("nan")
    t = _num(metrics, "time_to_success_s")
    speed = platform_x / t / CLIMB_SPEED_BEST_MPS if t > 0 else float("nan")
    terms = {"progress": (0.3, progress), "speed": (0.4, speed), "energy": (0.3, _energy_term(task, metrics))}
    return _combine(metrics, 60.0, terms, progress)


def score_stairs(metrics: Mapping[str, Any]) -> float:
    """``stairs`` (``Cheetah3/Stairs-v0``): W = 60 for standing on the platform.

    ==========  ======  ==========================================================
    term        weight  q
    ==========  ======  ==========================================================
    progress    0.3     max_x_m / platform_x_m (how far up the trunk got)
    speed       0.4     (platform_x_m / time_to_success_s) / 0.5 m/s: the time to
                        the platform (reference ≈ 0.2 m/s → 0.4); 0 without success
    energy      0.3     1 − cot / 10 (reference ≈ 4.8: climbing lifts the trunk)
    ==========  ======  ==========================================================

    progress of a failed episode: max_x_m / platform_x_m."""
    return _climb_score("stairs", metrics)


def score_rope_pull(metrics: Mapping[str, Any]) -> float:
    """``rope_pull`` (``Cheetah3/RopePull-v0``, flat): W = 50 for not falling to the time limit.

    ==========  ======  ==========================================================
    term        weight  q
    ==========  ======  ==========================================================
    tracking    0.4     exp(−(velocity_rmse_mps / 0.3)²): keeping the commanded
                        walk under the pulls (reference ≈ 0.19 m/s → 0.67)
    course      0.3     displacement_m / distance_m, the straightness of the path
                        (0 for a path under 1 m: standing still is not on course)
    energy      0.3     1 − cot / 6 (reference ≈ 2.8)
    ==========  ======  ==========================================================

    progress of a failed episode: pulls_completed / pulls (the pulls it withstood)."""
    distance = _num(metrics, "distance_m")
    course = _num(metrics, "displacement_m") / distance if distance >= MIN_COURSE_DISTANCE_M else 0.0
    pulls = _num(metrics, "pulls")
    progress = _num(metrics, "pulls_completed") / pulls if pulls > 0 else 0.0
    terms = {
        "tracking": (0.4, _gaussian(_num(metrics, "velocity_rmse_mps"), ROPE_TRACKING_SIGMA_MPS)),
        "course": (0.3, course),
        "energy": (0.3, _energy_term("rope_pull", metrics)),
    }
    return _combine(metrics, 50.0, terms, progress)


def score_rope_pull_stairs(metrics: Mapping[str, Any]) -> float:
    """``rope_pull_stairs`` (``Cheetah3/RopePull-v0``, ``terrain="stairs"``): the ``stairs``
    score (W = 60 for the platform; progress 0.3, speed 0.4, energy 0.3 with CoT worst at
    10; reference CoT ≈ 5.4) on the climb under pulls."""
    return _climb_score("rope_pull_stairs", metrics)


TASK_SCORES: dict[str, Callable[[Mapping[str, Any]], float]] = {
    "treadmill": score_treadmill,
    "stairs": score_stairs,
    "rope_pull": score_rope_pull,
    "rope_pull_stairs": score_rope_pull_stairs,
}


def episode_score(task_name: str, metrics: Mapping[str, Any]) -> float:
    """The score in [0, 100] of one episode of ``task_name`` from its ``info["metrics"]``
    (module docstring; each task's function documents its terms)."""
    if task_name not in TASK_SCORES:
        raise ValueError(f"task_name = {task_name!r}: expected one of {sorted(TASK_SCORES)}")
    if not isinstance(metrics, Mapping):
        raise ValueError(f"metrics = {metrics!r}: expected a mapping (an episode's info['metrics'])")
    return TASK_SCORES[task_name](metrics)
