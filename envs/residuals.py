"""Residual modes: how a policy's action enters the reference stack.

With ``residual=None`` the reference controller acts alone; the residual modes add a
learned correction at one declared injection point of the stack
(``controllers.interface.Residual``), held for the whole environment step:

=================  ======  ======================================================  ===========================
``residual``       shape   what one action unit adds                               injection point
=================  ======  ======================================================  ===========================
``None``           (0,)    nothing: the reference policy                           —
``forces``         (12,)   per leg (x, y, z): (30, 30, 60) N to the planned        ``residual_forces`` (stance
                           ground reaction force, heading frame (estimated yaw)    feet only)
``footholds``      (12,)   per leg (x, y): 0.08 m to the planned foothold,         ``residual_footholds``,
                           heading frame, [FR x, FR y, FL x, …]; then 4 × 0.05 m   ``residual_apex``
                           to the swing apex (FR, FL, HR, HL)
``joint_torques``  (12,)   0.1 × the peak joint torque, (23, 23, 26.45) N·m per    ``residual_torques`` (leg
                           (ab/ad, hip, knee), legs FR, FL, HR, HL                 level, every 4.5 kHz step)
``gait_timing``    (12,)   per leg (FR, FL, HR, HL): 0.05 cycle to the touchdown   ``residual_timing`` (the
                           offset (later when positive); then 4 × 0.1 of the       gait schedule, the MPC's
                           nominal swing to its duration, the period kept; then    contact table), then
                           4 × 0.05 m to the swing apex                            ``residual_apex``
=================  ======  ======================================================  ===========================

Actions are ``Box(-1, 1)`` (float32), clipped to it; ``residual_scale`` multiplies every
bound (``envs.constants``). Bounds are our choice: a correction of about 15 % of a trotting
stance foot's load (mg/2 ≈ 220 N), a foothold shift of about a third of a trotting step, a
tenth of the joint torque envelope, a tenth of a swing's length and a twentieth of a cycle
(25 ms of a trot; a shorter swing leaves room for a moved touchdown in a gait without
flight). The ``gait_timing`` mode moves the gait schedule, not a command: it is clamped to
the scheduler's rules (``controllers.gait.GaitScheduler.set_timing``: offsets within a
quarter cycle, every segment within the re-phasing range, and, for a gait without a flight
phase, never fewer legs in stance than the gait keeps), each leg takes it up at its next
touchdown or lift-off, and the step's info counts the clamps since reset
(``gait_timing_clamps``). The apex entries make a longer or shorter swing's height its
own. A zero action leaves the reference controller bit for
bit as without a residual (``tests/envs/test_env_api.py`` holds it). An action must be real
numbers (ints or floats; not bools, complex numbers or strings) of the declared shape, and
finite (large values are clipped); anything else raises ``ValueError`` naming the action,
and the environment is left as it was, ready for the next step. With ``residual=None`` the
action is ``None`` or an empty array of shape (0,).
"""

from __future__ import annotations

import math

import numpy as np

from cheetah3_gym.controllers.interface import Residual
from cheetah3_gym.envs.constants import (
    APEX_SCALE_M,
    FOOTHOLD_SCALE_M,
    FORCE_SCALE_N,
    GAIT_OFFSET_SCALE,
    JOINT_TORQUE_FRACTION,
    RESIDUAL_ACTION_SIZE,
    RESIDUAL_MODES,
    SWING_SCALE_FRACTION,
)
from cheetah3_gym.envs.validation import check_choice, short_repr
from cheetah3_gym.plant.rotations import rot_z

__all__ = ["ResidualInjection"]

try:
    from numpy._core.umath import clip as clip_ufunc
except ImportError:  # NumPy 1.x
    from numpy.core.umath import clip as clip_ufunc
"""The ufunc ``np.clip`` calls, the same results without its Python wrapper (about 8 µs a
call, once a step for the action)."""

_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


class ResidualInjection:
    """One residual mode with its scaled bounds: checks an action (:meth:`action_array`)
    and turns a checked action into the stack's ``Residual`` (:meth:`residual`)."""

    def __init__(self, mode: str | None, scale: float, joint_max_torque: np.ndarray):
        check_choice("residual", mode, RESIDUAL_MODES)
        self.mode = mode
        self.action_size = 0 if mode is None else RESIDUAL_ACTION_SIZE
        self._shape = (self.action_size,)
        self.torque_scale = (JOINT_TORQUE_FRACTION * np.tile(joint_max_torque, 4)) * scale
        self.force_scale = FORCE_SCALE_N * scale
        self.foothold_scale = FOOTHOLD_SCALE_M * scale
        self.apex_scale = APEX_SCALE_M * scale
        self.offset_scale = GAIT_OFFSET_SCALE * scale
        self.swing_scale = SWING_SCALE_FRACTION * scale

    def action_array(self, action) -> np.ndarray | None:
        """The action as a float64 array of the declared shape, finite and clipped to
        [-1, 1] (a new array), or ``None`` where the mode is ``None``; ``ValueError``
        naming it otherwise: real numbers only (no bools, complex numbers, strings or
        objects); ``None`` or an empty array of shape (0,) where the mode is ``None``."""
        if (
            type(action) is np.ndarray
            and action.dtype in _FAST_DTYPES
            and action.shape == self._shape
            and self.action_size
        ):
            a = action.astype(np.float64)  # the common case: a float array of the right shape
        else:
            a = self._checked_array(action)
            if a is None:
                return None
        if not np.isfinite(a).all():
            raise ValueError(
                f"action = {a!r} holds NaN or infinite values: expected finite values in [-1, 1]"
            )
        return clip_ufunc(a, -1.0, 1.0)

    def _checked_array(self, action) -> np.ndarray | None:
        if action is None:
            if self.mode is None:
                return None
            raise ValueError(
                f"action = None: expected an array of shape ({self.action_size},) for residual={self.mode!r}"
            )
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # ragged nested sequences
            raise ValueError(
                f"action = {short_repr(action)}: expected an array of real numbers of "
                f"shape ({self.action_size},)"
            ) from None
        if a.dtype.kind not in "iuf":
            raise ValueError(
                f"action = {short_repr(action)}: expected real numbers (int or float), got dtype {a.dtype}"
            )
        if self.mode is None:
            if a.shape != (0,):
                raise ValueError(
                    f"action has shape {a.shape}: residual=None takes no action "
                    "(None or an empty array of shape (0,))"
                )
            return None
        if a.shape != self._shape:
            raise ValueError(
                f"action has shape {a.shape}: expected ({self.action_size},) for residual={self.mode!r}"
            )
        return a.astype(np.float64)

    def residual(self, a: np.ndarray, yaw: float) -> Residual:
        """The stack's ``Residual`` of a checked action ``a``, from the heading frame (the
        estimated ``yaw``, rad) to the controller's world frame. ``+ 0.0`` turns −0.0 into
        0.0, so that a zero action is exactly the zero residual. The arrays are finite
        (the action was checked) and built here: ``Residual.from_checked`` takes them
        without copies or tests."""
        if self.mode == "forces":
            f = a.reshape(4, 3) * self.force_scale
            return Residual.from_checked(forces=f @ rot_z(yaw).T + 0.0)
        if self.mode == "footholds":
            # In plain floats (the same IEEE operations as NumPy's elementwise ones, without
            # a dozen small-array calls: about 15 µs a step).
            c, s = math.cos(yaw), math.sin(yaw)
            k, h = self.foothold_scale, self.apex_scale
            v = a.tolist()
            fh = []
            for i in range(0, 8, 2):
                x, y = v[i] * k, v[i + 1] * k
                fh.append((c * x - s * y + 0.0, s * x + c * y + 0.0))
            return Residual.from_checked(footholds=np.array(fh), apex=np.array([u * h + 0.0 for u in v[8:]]))
        if self.mode == "gait_timing":  # no frame: times and heights
            return Residual.from_checked(
                phase_offsets=a[:4] * self.offset_scale + 0.0,
                swing_scale=a[4:8] * self.swing_scale + 0.0,
                apex=a[8:] * self.apex_scale + 0.0,
            )
        return Residual.from_checked(torques=a * self.torque_scale + 0.0)
