"""Standing manoeuvres of the balance controller: a commanded body pose and a free leg.

Paper Sec. IV-B, Fig. 6: the robot "balance[s] in extreme configurations" (6b) and, with a
continuous hip and a chain-driven knee, can "rotate its legs fully above its body" and
"omni-directionally rotate the knee joint" (6c). Both are standing behaviours of the same
stack; nothing here is used by the tasks.

**Body pose** (:class:`BodyPose`, ``LocomotionController.set_body_pose``): roll, pitch and
height offsets added to the desired orientation ``R_d`` and CoM height of the balance QP
(eq. 2–3) or the MPC reference (eq. 5) while a standing gait runs. The offsets move toward
their targets at bounded rates (``roll_rate`` rad/s, ``height_rate`` m/s), so a new target
is never a step in the reference; a switch to a walking gait sends the targets back to zero
at the same rates.

**Free leg** (:class:`LimbMotion`, ``LocomotionController.start_limb_motion``): one leg
leaves the ground and follows joint-space waypoints while the other three carry the
robot. The sequence, with t the time since the start:

1. ``0 ≤ t < shift_s``: the leg stays in stance; the support polygon of eq. (10)–(15) sees
   it pass from mid-stance through lift-off to mid-swing (its weight Φ goes 1 → ½ → 0), so
   the desired CoM slides onto the support triangle of the other three feet exactly as it
   would before a scheduled lift-off, only slower;
2. the leg is out of the contact set (the QP of eq. 2–3 gives it no force, the estimator
   of eq. 19–23 stops trusting it as a foothold) and its leg controller runs joint PD,
   ``τ = K_pj (q_d − q) + K_dj (q̇_d − q̇)`` (eq. 8's joint-PD special case), along a
   cosine-blended path from the leg's joint angles at lift-off through the waypoints and
   back to the standing angles;
3. the leg is back in the contact set and the polygon weight ramps back 0 → ½ → 1 over
   ``shift_s``; then the manoeuvre ends.

Contact events are off during the manoeuvre (the schedule of a standing gait is taken as
truth) and so is the standing push recovery, which would otherwise read the CoM shift as a
push and start stepping. The free foot's last foothold is kept for the ground plane of
eq. (16)–(18): the contact events would otherwise take the moving foot as planted, tilt the
plane and with it the desired posture.

:func:`leg_above_body` is the manoeuvre of the report's Fig. 6c (``cheetah3 run --gait stand
--lift-leg FR``); ``cheetah3 run --pose R,P,H`` commands a body pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cheetah3_gym.plant.params import LEG_NAMES

__all__ = [
    "BodyPose",
    "LimbMotion",
    "LimbMotionRun",
    "BODY_POSE_LIMITS",
    "LEG_ABOVE_BODY_WAYPOINTS",
    "LEG_ABOVE_BODY_DURATIONS",
    "leg_above_body",
]

#: Largest commanded pose offsets: roll, pitch (rad), height (m). The ab/ad range (±50°)
#: and the knee's reach bound the roll and pitch a four-foot stance can take; the height
#: offset keeps the legs between 45 % and 90 % extension.
BODY_POSE_LIMITS = (0.5, 0.5, 0.15)


def _finite(name: str, v) -> float:
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float, np.integer, np.floating))
        or not math.isfinite(v)
    ):
        raise ValueError(f"{name} = {v!r}: expected a finite number")
    return float(v)


@dataclass(frozen=True)
class BodyPose:
    """Roll, pitch (rad) and height (m) offsets of the standing posture (Fig. 6b), with the
    rates at which the reference moves toward them."""

    roll: float = 0.0
    pitch: float = 0.0
    height: float = 0.0
    roll_rate: float = 0.4
    """rad/s, for roll and pitch alike."""
    height_rate: float = 0.1
    """m/s."""

    def __post_init__(self) -> None:
        for name, lim in zip(("roll", "pitch", "height"), BODY_POSE_LIMITS, strict=True):
            v = _finite(name, getattr(self, name))
            if abs(v) > lim:
                raise ValueError(f"{name} = {v!r}: expected within ±{lim}")
        for name in ("roll_rate", "height_rate"):
            v = _finite(name, getattr(self, name))
            if v <= 0:
                raise ValueError(f"{name} = {v!r}: expected a positive rate")

    def step_toward(self, current: np.ndarray, dt: float) -> None:
        """Move ``current`` (roll, pitch, height) toward this pose by one tick, in place."""
        target = (self.roll, self.pitch, self.height)
        rates = (self.roll_rate, self.roll_rate, self.height_rate)
        for k in range(3):
            d = target[k] - current[k]
            step = rates[k] * dt
            current[k] = target[k] if abs(d) <= step else current[k] + math.copysign(step, d)


@dataclass(frozen=True)
class LimbMotion:
    """Lift ``leg`` and move it through joint-space ``waypoints`` (Fig. 6c).

    ``waypoints`` are (ab/ad, hip, knee) joint angles in rad, reached one after another in
    ``durations`` s each (cosine-blended, at rest at every waypoint); a last segment of
    ``return_s`` brings the leg back to the standing angles, where it re-enters the contact
    set. The hip is a continuous joint, so hip angles beyond ±π are reached by turning
    through them (−π: the thigh straight up, knees-forward convention: hip 0 points the
    thigh down, a negative hip turns the foot forward).
    """

    leg: str
    waypoints: tuple[tuple[float, float, float], ...]
    durations: tuple[float, ...]
    return_s: float = 1.0
    shift_s: float = 1.0
    """CoM shift onto the support triangle before lift-off (and back after touchdown), s."""
    kp_joint: float = 120.0
    """Joint stiffness of the free leg, N·m/rad."""
    kd_joint: float = 3.0
    """Joint damping of the free leg, N·m·s/rad."""

    def __post_init__(self) -> None:
        if self.leg not in LEG_NAMES:
            raise ValueError(f"leg = {self.leg!r}: expected one of {LEG_NAMES}")
        try:
            wp = np.asarray(self.waypoints, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"waypoints = {self.waypoints!r}: expected (N, 3) joint angles in rad") from exc
        if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 1:
            raise ValueError(f"waypoints has shape {wp.shape}: expected (N, 3) with N >= 1")
        if not np.isfinite(wp).all():
            raise ValueError(f"waypoints = {self.waypoints!r}: expected finite angles")
        if len(self.durations) != wp.shape[0]:
            raise ValueError(
                f"durations = {self.durations!r}: expected one duration per waypoint ({wp.shape[0]})"
            )
        for i, d in enumerate(self.durations):
            if _finite(f"durations[{i}]", d) < 0.05:
                raise ValueError(f"durations[{i}] = {d!r}: expected at least 0.05 s")
        for name in ("return_s", "shift_s"):
            if _finite(name, getattr(self, name)) < 0.05:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected at least 0.05 s")
        for name in ("kp_joint", "kd_joint"):
            if _finite(name, getattr(self, name)) < 0:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected >= 0")

    @property
    def leg_index(self) -> int:
        return LEG_NAMES.index(self.leg)

    @property
    def duration(self) -> float:
        """Whole manoeuvre, s: shift, free motion, return, shift back."""
        return 2 * self.shift_s + sum(self.durations) + self.return_s


class LimbMotionRun:
    """A :class:`LimbMotion` in progress: what the controller substitutes each tick."""

    def __init__(self, motion: LimbMotion, stand_q: np.ndarray, dt: float):
        """``stand_q``: the leg's standing joint angles (3,), where the path ends."""
        self.motion = motion
        self.leg = motion.leg_index
        self.dt = dt
        self.tick = 0
        self._stand_q = np.array(stand_q, dtype=float)
        self.knots = None  # set at lift-off, from the measured joint angles
        self.times = np.cumsum([0.0, *motion.durations, motion.return_s])
        self.q_des = self._stand_q.copy()
        self.qd_des = np.zeros(3)
        self.phase = "shift"
        self.done = False
        # The support polygon's view of the free leg (eq. 10-12): phase and scheduled contact.
        self.poly_phase = np.zeros(4)
        self.poly_scheduled = np.ones(4, dtype=bool)

    def advance(self, q_leg: np.ndarray, gait_phase: np.ndarray, gait_scheduled: np.ndarray) -> None:
        """One tick: the phase, the polygon view and (while free) the joint targets."""
        m = self.motion
        t = self.tick * self.dt
        self.tick += 1
        s1 = m.shift_s
        t_free = self.times[-1]
        self.poly_phase[:] = gait_phase
        self.poly_scheduled[:] = gait_scheduled
        i = self.leg
        if t < s1:  # slide the CoM target onto the triangle: Φ 1 → ½ (stance) → 0 (swing)
            self.phase = "shift"
            u = t / s1
            self._polygon_leg(u)
            return
        if t < s1 + t_free:
            if self.knots is None:
                self.knots = np.vstack([q_leg, np.asarray(m.waypoints, dtype=float), self._stand_q])
            self.phase = "free"
            self.poly_phase[i] = 0.5
            self.poly_scheduled[i] = False
            self._joint_targets(t - s1)
            return
        if t < 2 * s1 + t_free:  # back in the contact set, polygon ramps 0 → ½ → 1
            self.phase = "return"
            u = (t - s1 - t_free) / s1
            self._polygon_leg(1.0 - u)
            return
        self.phase = "done"
        self.done = True

    @property
    def in_stance(self) -> bool:
        return self.phase != "free"

    def _polygon_leg(self, u: float) -> None:
        """Polygon view of the free leg at progress ``u`` ∈ [0, 1] of the shift: the second
        half of a stance phase, then the first half of a swing (eq. 10–12)."""
        i = self.leg
        if u < 0.5:
            self.poly_scheduled[i] = True
            self.poly_phase[i] = 0.5 + u
        else:
            self.poly_scheduled[i] = False
            self.poly_phase[i] = u - 0.5

    def _joint_targets(self, t: float) -> None:
        times = self.times
        k = min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2)
        t0, t1 = times[k], times[k + 1]
        a, b = self.knots[k], self.knots[k + 1]
        s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        blend = 0.5 * (1.0 - math.cos(math.pi * s))
        rate = 0.5 * math.pi * math.sin(math.pi * s) / (t1 - t0)
        self.q_des[:] = a + (b - a) * blend
        self.qd_des[:] = (b - a) * rate


#: Fig. 6c: a right leg's joint-space path above the body (ab/ad, hip, knee in rad,
#: knees-forward convention: hip 0 points the thigh down, −π straight up), and seconds per
#: waypoint. Foot up under the body, leg forward, leg straight up above the trunk, knee
#: bent backward with the ab/ad out, knee bent forward, and down again (then back to the
#: standing angles and into the contact set). A left leg mirrors the ab/ad angles.
LEG_ABOVE_BODY_WAYPOINTS = (
    (0.0, -0.9, 2.2),
    (0.0, -2.2, 1.2),
    (0.0, -3.0, 0.3),
    (0.3, -3.0, -1.4),
    (0.0, -3.0, 1.4),
    (0.0, -1.2, 1.8),
)
LEG_ABOVE_BODY_DURATIONS = (0.6, 0.8, 0.8, 0.8, 0.8, 0.9)


def leg_above_body(leg: str = "FR") -> LimbMotion:
    """The Fig. 6c manoeuvre for ``leg``: :data:`LEG_ABOVE_BODY_WAYPOINTS` (ab/ad mirrored
    for a left leg, so "out" stays away from the body)."""
    if leg not in LEG_NAMES:
        raise ValueError(f"leg = {leg!r}: expected one of {LEG_NAMES}")
    side = -1.0 if leg in ("FR", "HR") else 1.0  # the right legs' ab/ad "out" is +
    wp = tuple((-side * a, h, k) for a, h, k in LEG_ABOVE_BODY_WAYPOINTS)
    return LimbMotion(leg, wp, LEG_ABOVE_BODY_DURATIONS)
