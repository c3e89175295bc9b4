"""The reference stack's one boundary: ``LocomotionController.step(reading, command,
residual) -> StackOutput``.

* ``StackCommand``: the operator's input for one tick (velocity, turning rate and, when
  it changes, the gait);
* ``Residual``: a learned correction at the stack's injection points (planned forces,
  footholds, swing apex, joint torques, the gait schedule's timing), in the world frame
  the controller plans in;
* ``StackOutput``: everything the controller tells the world after a tick: the leg
  command, the state estimate, gait and contact state, the planned forces and footholds,
  and ``Diagnostics`` (solver results, fallbacks, estimator resets, contact events).

Environments, runners and benchmarks use these and nothing else of the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from cheetah3_gym.plant.records import LegCommand


class StackCommand(NamedTuple):
    """Operator command for one tick: body-frame forward and lateral velocity (m/s),
    turning rate (rad/s), and the gait. ``gait=None`` keeps the configured gait; the
    controller switches gait when ``gait`` differs from the previous tick's command
    (an edge, so a gait held in the command is switched to once)."""

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    gait: str | None = None

    def check(self) -> None:
        vx, vy, w = self.vx, self.vy, self.yaw_rate
        if type(vx) is float and type(vy) is float and type(w) is float and math.isfinite(vx + vy + w):
            return  # the common case, in one test
        for name, v in (("vx", self.vx), ("vy", self.vy), ("yaw_rate", self.yaw_rate)):
            if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r}: expected a finite number")


def _array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    if value is None:
        return np.zeros(shape)
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"Residual.{name} has shape {a.shape}: expected {shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"Residual.{name} = {a!r} holds NaN or infinite values: expected finite values")
    return a


_FIELD_SHAPES = (
    ("forces", (4, 3)),
    ("footholds", (4, 2)),
    ("apex", (4,)),
    ("torques", (12,)),
    ("phase_offsets", (4,)),
    ("swing_scale", (4,)),
)
"""Residual's fields and their shapes, in declaration order."""


@dataclass(frozen=True)
class Residual:
    """A learned correction to the reference stack, held until the next residual.

    All quantities in the world frame (the controller's planning frame); zeros leave
    every command bit for bit as without a residual."""

    forces: np.ndarray | None = None
    """(4, 3) N added to the planned ground reaction forces of stance feet (FR, FL, HR, HL)."""
    footholds: np.ndarray | None = None
    """(4, 2) m added to the planned footholds (x, y)."""
    apex: np.ndarray | None = None
    """(4,) m added to the swing apex height."""
    torques: np.ndarray | None = None
    """(12,) N·m added at the leg level (every 4.5 kHz step), legs × (ab/ad, hip, knee)."""
    phase_offsets: np.ndarray | None = None
    """(4,) cycles of the gait period added to each leg's touchdown offset in the gait
    schedule (positive: later), ``controllers.gait.GaitScheduler.set_timing``."""
    swing_scale: np.ndarray | None = None
    """(4,) k: each leg's scheduled swing lasts (1 + k) times nominal within the same
    period (``GaitScheduler.set_timing``; clamped to the scheduler's rules there)."""

    def __post_init__(self) -> None:
        for name, shape in _FIELD_SHAPES:
            a = _array(getattr(self, name), shape, name)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @classmethod
    def from_checked(cls, **fields: np.ndarray) -> Residual:
        """The residual of arrays whose values the caller has already checked finite (an
        environment's clipped and scaled action): each a float64 array of its field's
        shape, taken as it is and made read-only, the fields not given
        ``ZERO_RESIDUAL``'s zeros; the same residual as ``Residual(**fields)`` without
        its copies and finiteness tests (about 20 µs a step). A field of another name,
        shape or dtype raises ``ValueError``."""
        res = object.__new__(cls)
        for name, shape in _FIELD_SHAPES:
            a = fields.pop(name, None)
            if a is None:
                a = getattr(ZERO_RESIDUAL, name)
            elif type(a) is not np.ndarray or a.shape != shape or a.dtype != np.float64:
                raise ValueError(
                    f"Residual.{name} = {a!r}: expected a float64 array of shape {shape} (from_checked)"
                )
            else:
                a.setflags(write=False)
            object.__setattr__(res, name, a)
        if fields:
            raise ValueError(
                f"Residual.from_checked({', '.join(sorted(fields))}=...): expected fields of Residual"
            )
        return res


ZERO_RESIDUAL = Residual()
"""The residual of the reference controller alone."""


@dataclass
class Diagnostics:
    """Counters since the last reset and this tick's solver results."""

    mpc_solves: int = 0
    mpc_failures: int = 0
    qp_solves: int = 0
    qp_failures: int = 0
    plan_reuses: int = 0
    """Ticks that used an MPC plan older than one re-planning interval (after failures)."""
    qp_fallbacks: int = 0
    """Ticks that fell back from the MPC to the balance QP."""
    stand_fallbacks: int = 0
    """Ticks that fell back to the safe joint-PD stand."""
    estimator_resets: int = 0
    early_touchdowns: int = 0
    late_touchdowns: int = 0
    push_recoveries: int = 0
    steps_detected: int = 0
    gait_timing_clamps: int = 0
    """Clamps of the gait-timing residual to the scheduler's rules
    (``controllers.gait.GaitScheduler.set_timing``)."""
    mpc_solve_times_s: list = field(default_factory=list)
    """Wall time of every MPC solve since reset, s."""
    qp_solve_times_s: list = field(default_factory=list)
    """Wall time of every balance-QP solve since reset, s."""
    mpc_status: str = ""
    """This tick's MPC result (``""`` when it did not solve)."""
    qp_status: str = ""
    """This tick's balance-QP result (``""`` when it did not solve)."""
    force_source: str = ""
    """Where this tick's forces came from: ``mpc``, ``mpc_reused``, ``qp``, ``qp_fallback``,
    ``stand``."""

    COUNTERS = (
        "mpc_solves",
        "mpc_failures",
        "qp_solves",
        "qp_failures",
        "plan_reuses",
        "qp_fallbacks",
        "stand_fallbacks",
        "estimator_resets",
        "early_touchdowns",
        "late_touchdowns",
        "push_recoveries",
        "steps_detected",
        "gait_timing_clamps",
    )

    @property
    def solver_failures(self) -> int:
        return self.mpc_failures + self.qp_failures

    @property
    def fallbacks(self) -> int:
        return self.qp_fallbacks + self.stand_fallbacks

    def counters(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in self.COUNTERS}


@dataclass
class StackOutput:
    """What the controller reports after ``reset`` and after every tick.

    The controller refreshes one ``StackOutput`` in place every tick, and its arrays are
    the controller's own: read them before the next ``step`` and copy what must be kept.
    After ``reset`` (before the first tick) ``estimate`` is the standing state the
    estimator starts from and ``contact_probability`` is the gait schedule."""

    command: LegCommand
    """Leg command for the leg controllers (Fig. 3)."""
    estimate: object
    """``controllers.estimation.StateEstimate``."""
    gait_phase: np.ndarray
    """(4,) phase within the current stance or swing segment, [0, 1]."""
    scheduled_contact: np.ndarray
    """(4,) bool, the gait schedule's stance legs."""
    control_contact: np.ndarray
    """(4,) bool, the legs the controller treats as stance."""
    contact_probability: np.ndarray
    """(4,) fused contact probability (Sec. III-A)."""
    planned_forces: np.ndarray
    """(4, 3) ground reaction forces commanded to the stance feet, world frame, N (residual
    included; zero for swing legs)."""
    footholds: np.ndarray
    """(4, 3) planned touchdown points of the swing feet, world frame, m."""
    diagnostics: Diagnostics
    ticks: int = 0
    """Ticks since reset."""
