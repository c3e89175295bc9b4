"""Event-based gait scheduler, paper Sec. III-A.

"The Cheetah's gait is defined by an event-based finite state machine that uses a
leg-independent phase variable to schedule nominal contact and swing phases." Each leg
runs its own clock through alternating scheduled stance and swing *segments*; the
scheduled contact ``s_φ`` (paper Sec. III-A) is which kind of segment a leg is in, and
the phase ``φ ∈ [0, 1)`` is how far through that segment it is. The nominal plan is then
modified by contact events reported by the contact detector (``ŝ``, ref. [11]):

* **early touchdown**: contact detected during a scheduled swing, past
  ``early_contact_min_phase`` of it. The leg is treated as in contact
  (``EARLY_CONTACT``) for the rest of that swing and through the following scheduled
  stance; its next swing starts on schedule.
* **late touchdown**: scheduled stance but no contact detected once
  ``late_contact_grace`` has passed since the scheduled touchdown. The leg is in
  ``LATE_CONTACT`` (not used for support; the swing controller keeps extending the foot
  downward to search for the ground) until contact is detected, then ``STANCE``. If the
  scheduled stance ends without contact, the next swing starts on schedule. Other legs
  never wait for it.

Once a leg has touched down in a contact period it stays ``STANCE``/``EARLY_CONTACT``
until its scheduled lift-off even if the estimate drops (the estimate normally drops
a little before lift-off as the load goes to zero); a late touchdown is a *missing*
touchdown, not a lost contact.

Gait timing
-----------
A gait is data (:class:`Gait`): a period ``T``, a stance fraction per leg and a phase
offset per leg giving when in the cycle each leg touches down. A global gait clock
``θ ∈ [0, 1)`` runs at ``1 / T``; leg ``i`` should touch down when ``θ = offset_i`` and
lift off when ``θ = offset_i + stance_fraction_i`` (mod 1). A leg's segment durations are
fixed when the segment starts (so ``φ`` grows monotonically from 0 to 1 within each
segment and a leg can never jump from mid-swing into a scheduled stance). At each of its
touchdowns and lift-offs a leg compares the clock with where it should be and sets its
next segment to the nominal duration minus the phase error, clipped to
``[min_segment_scale, max_segment_scale]`` times nominal. In steady state the error is
zero and the durations are exactly ``T·sf`` and ``T·(1 − sf)``.

Transitions (:meth:`GaitScheduler.set_gait`) blend the period, the per-leg offsets (along
the shorter way round the circle, delaying legs on ties) and stance fractions linearly
over ``transition_time``; legs pick up the blended values at their next segment boundary,
so the change is smooth and every swing keeps at least ``min_segment_scale`` of its
nominal length. Gaits with a stance fraction of 1 for a leg (``stand``) hold that leg in
a permanent stance: a leg going to stand finishes its current swing and stays down; a
leg leaving stand lifts off at its next scheduled lift-off in the new gait.

Gait-timing residual
--------------------
A learned policy may move the schedule (:meth:`GaitScheduler.set_timing`, the per-leg
phase offsets and swing-duration scaling of modular residual learning, e.g. Yang et al.,
CoRL 2021): leg ``i``'s touchdown offset becomes ``offset_i + Δφ_i`` and its swing lasts
``(1 + k_i) T (1 − sf_i)`` within the same period, its stance fraction becoming
``sf_i − k_i (1 − sf_i)``. The residual changes no segment in progress: each leg takes it
up at its next touchdown or lift-off through the re-phasing rule above (so segments stay
within ``[min_segment_scale, max_segment_scale]`` of nominal and ``φ`` stays monotonic),
and the MPC's :meth:`~GaitScheduler.contact_table` rolls the same state forward, so the
plan and the executed schedule agree; the stance time ``T_cφ`` of eq. (6) that the
footholds use (``stance_duration``) is the moved one too (Sec. III-A itself states no
equation for the schedule). The safe transition rule of gait changes
(:meth:`~GaitScheduler.safe_transition_time`: never fewer legs in stance than the gait
keeps) holds for the residual too: a residual that would break it is shrunk, and the
clamps are counted (:attr:`GaitScheduler.timing_clamps`).

Frames and order: legs FR, FL, HR, HL (``cheetah3_gym.plant.params``). Times in s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.records import param_record

__all__ = [
    "ContactState",
    "Gait",
    "GAITS",
    "register_gait",
    "unregister_gait",
    "get_gait",
    "GaitSchedulerConfig",
    "GaitScheduler",
    "GAIT_PARAMS",
    "TIMING_OFFSET_MAX",
    "GaitClockState",
    "gait_clock_state",
    "gait_views",
    "gait_params",
    "gait_step",
]


class ContactState(IntEnum):
    """Per-leg state of the event-based gait FSM (paper Sec. III-A)."""

    SWING = 0
    """Scheduled swing, no contact expected."""
    STANCE = 1
    """Scheduled stance, contact detected (or still within the touchdown grace time)."""
    EARLY_CONTACT = 2
    """Scheduled swing, but the foot touched down early: treated as stance."""
    LATE_CONTACT = 3
    """Scheduled stance, but no touchdown detected yet: the foot searches downward."""


# ---------------------------------------------------------------------------------------
# Gaits
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Gait:
    """A periodic gait: period (s), per-leg stance fraction and touchdown phase offset.

    ``stance_fraction[i] ∈ (0, 1]``: fraction of the period leg ``i`` is in scheduled
    stance; 1 means always in stance. ``offsets[i] ∈ [0, 1)``: the gait-clock phase at
    which leg ``i`` touches down. Legs FR, FL, HR, HL.
    """

    name: str
    period: float
    stance_fraction: tuple[float, float, float, float]
    offsets: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Gait.name = {self.name!r}: expected a non-empty string")
        period = float(self.period)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"Gait {self.name!r}: period = {self.period!r}: expected a finite number > 0 s")
        sf = _four_floats(self.stance_fraction, f"Gait {self.name!r}: stance_fraction")
        off = _four_floats(self.offsets, f"Gait {self.name!r}: offsets")
        if any(not (0.0 < v <= 1.0) for v in sf):
            raise ValueError(
                f"Gait {self.name!r}: stance_fraction = {self.stance_fraction!r}: "
                f"expected four values in (0, 1]"
            )
        if any(not (0.0 <= v < 1.0) for v in off):
            raise ValueError(
                f"Gait {self.name!r}: offsets = {self.offsets!r}: expected four values in [0, 1)"
            )
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "stance_fraction", sf)
        object.__setattr__(self, "offsets", off)

    @cached_property
    def is_standing(self) -> bool:
        """True when every leg is always in stance."""
        return all(v >= 1.0 for v in self.stance_fraction)

    @cached_property
    def min_stance_legs(self) -> int:
        """Fewest legs in scheduled stance at any instant of the steady gait (0 for gaits
        with a flight phase), sampled at 1000 points of the cycle."""
        theta = np.arange(1000) / 1000.0
        off = np.asarray(self.offsets)[:, None]
        sf = np.asarray(self.stance_fraction)[:, None]
        stance = ((theta[None, :] - off) % 1.0) < sf
        return int(stance.sum(axis=0).min())

    @property
    def stance_durations(self) -> tuple[float, ...]:
        """Nominal stance time per leg, s."""
        return tuple(self.period * v for v in self.stance_fraction)

    @property
    def swing_durations(self) -> tuple[float, ...]:
        """Nominal swing time per leg, s (0 for a leg always in stance)."""
        return tuple(self.period * (1.0 - v) for v in self.stance_fraction)


def _four_floats(value, what: str) -> tuple[float, float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r}: expected four numbers") from None
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} = {value!r}: expected four finite numbers (FR, FL, HR, HL)")
    return tuple(float(v) for v in arr)


def _four_array(value, what: str) -> np.ndarray:
    """:func:`_four_floats` as a new float64 (4,) array; a float64 array of that shape is
    tested and copied without the round trip through floats (the same values)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (4,):
        if np.isfinite(value).all():
            return value.copy()
    return np.asarray(_four_floats(value, what))


def _gait(name, period, sf, offsets) -> Gait:
    if np.isscalar(sf):
        sf = (sf,) * 4
    return Gait(name, period, tuple(sf), tuple(offsets))


#: Registered gaits by name. Numbers from REFERENCE.md, "MIT code phase-based scheduler"
#: (period s, stance fraction, touchdown offsets FR, FL, HR, HL). ``stand`` has no
#: rhythm; its 0.5 s period only drives the gait clock. The "three-foot" gait of that
#: table (one leg held up for good) needs a permanent swing, which this scheduler does
#: not model, so it is not registered. A read-only view: gaits are added only through
#: :func:`register_gait` (and removed through :func:`unregister_gait`).
_REGISTRY: dict[str, Gait] = {}
GAITS: Mapping[str, Gait] = MappingProxyType(_REGISTRY)
_BUILT_IN: frozenset[str] = frozenset()


def register_gait(gait: Gait, overwrite: bool = False) -> Gait:
    """Add ``gait`` (a :class:`Gait`, whose table its constructor has checked) to
    :data:`GAITS` under ``gait.name``; an existing name needs ``overwrite=True``, and the
    built-in gaits cannot be replaced. Returns the gait."""
    if not isinstance(gait, Gait):
        raise ValueError(f"gait = {gait!r}: expected a Gait (name, period, stance fractions, offsets)")
    if gait.name in _REGISTRY and not overwrite:
        raise ValueError(f"gait name {gait.name!r} is already registered: pass overwrite=True to replace it")
    if gait.name in _BUILT_IN and _REGISTRY[gait.name] != gait:
        raise ValueError(f"gait name {gait.name!r} is a built-in gait: register yours under another name")
    _REGISTRY[gait.name] = gait
    return gait


def unregister_gait(name: str) -> Gait:
    """Remove the gait registered as ``name`` (not a built-in one); returns it."""
    if name in _BUILT_IN:
        raise ValueError(f"gait name {name!r} is a built-in gait: it cannot be removed")
    if name not in _REGISTRY:
        raise ValueError(f"gait name {name!r} is not registered: expected one of {sorted(_REGISTRY)}")
    return _REGISTRY.pop(name)


def get_gait(gait: str | Gait) -> Gait:
    """The registered gait called ``gait`` (a :class:`Gait` passes through)."""
    if isinstance(gait, Gait):
        return gait
    try:
        return GAITS[gait]
    except (KeyError, TypeError):
        raise ValueError(f"gait = {gait!r}: expected one of {sorted(GAITS)}") from None


for _g in (
    _gait("stand", 0.5, 1.0, (0.0, 0.0, 0.0, 0.0)),
    _gait("trot", 0.5, 0.5, (0.0, 0.5, 0.5, 0.0)),
    _gait("trot-run", 0.4, 0.4, (0.0, 0.5, 0.5, 0.0)),
    _gait("pace", 0.35, 0.5, (0.0, 0.5, 0.0, 0.5)),
    # Bound: 0.3 s period, 0.4 stance fraction (120 ms stance, 30 ms flights), between the
    # MIT table's 0.4 s / 0.4 and the MPC paper's 90 ms stance / 210 ms swing. On this plant
    # the 0.4 s bound pitches ±20° and falls within seconds at 1.5 m/s; 0.3 s holds it
    # (benchmarks/stack_cases.py).
    _gait("bound", 0.3, 0.4, (0.0, 0.0, 0.5, 0.5)),
    # Pronk and rotary gallop: the MIT code's MPC gait table (offsets and stance in 10 MPC
    # steps: pronk (0,0,0,0)/4, gallop (0,2,7,9)/4), at 0.3 s like the bound. Tried in
    # closed loop (Kalman estimator, contact detection, noise; 8 s, seed 0): the phase-based
    # timings fall within 1 s of the switch (pronk 0.5 s / 0.5 and the MPC paper's 150 ms
    # stance / 350 ms flight; gallop 0.4 s / 0.2, 80 ms stances), the 0.3 s ones hold
    # (pronk 0.5 m/s within 4°, gallop 2 m/s within 7° of roll and pitch).
    _gait("pronk", 0.3, 0.4, (0.0, 0.0, 0.0, 0.0)),
    _gait("gallop", 0.3, 0.4, (0.0, 0.2, 0.7, 0.9)),
    _gait("walk", 1.25, 0.8, (0.25, 0.0, 0.75, 0.5)),
):
    register_gait(_g)
del _g
_BUILT_IN = frozenset(_REGISTRY)


# ---------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GaitSchedulerConfig:
    """Tuning of the event-based scheduler. Every default is our own choice (the paper
    gives none), with the reason beside it."""

    early_contact_min_phase: float = 0.5
    """An early touchdown is accepted only past this fraction of the scheduled swing.
    Earlier contacts are a trip (the foot caught an obstacle while rising) and the swing
    continues. 0.5: the foot is descending in the second half of the swing (apex at mid
    swing, REFERENCE.md swing leg)."""
    late_contact_grace: float = 0.01
    """s after the scheduled touchdown before a missing contact counts as late: the
    estimated force needs a few ms to rise past the detector's threshold after a nominal
    touchdown (1 kHz loop); 10 ms is 4 % of a trot stance."""
    min_segment_scale: float = 0.75
    """Shortest segment while re-phasing, as a fraction of nominal: keeps swings long
    enough to clear the ground during transitions."""
    max_segment_scale: float = 1.5
    """Longest segment while re-phasing, as a fraction of nominal."""
    phase_correction_gain: float = 1.0
    """Fraction of a leg's phase error removed in its next segment (1: all of it, within
    the scale limits)."""
    default_transition_time: float = 1.0
    """s over which :meth:`GaitScheduler.set_gait` blends period, offsets and stance
    fractions when no time is given: about two gait cycles, so that a half-cycle offset
    change needs only about 25 % longer segments."""

    def __post_init__(self) -> None:
        for name in (
            "early_contact_min_phase",
            "late_contact_grace",
            "min_segment_scale",
            "max_segment_scale",
            "phase_correction_gain",
            "default_transition_time",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"GaitSchedulerConfig.{name} = {v!r}: expected a finite number")
        if not 0.0 <= self.early_contact_min_phase < 1.0:
            raise ValueError(
                f"GaitSchedulerConfig.early_contact_min_phase = "
                f"{self.early_contact_min_phase!r}: expected in [0, 1)"
            )
        if self.late_contact_grace < 0.0:
            raise ValueError(
                f"GaitSchedulerConfig.late_contact_grace = {self.late_contact_grace!r}: expected >= 0 s"
            )
        if not 0.0 < self.min_segment_scale <= 1.0 <= self.max_segment_scale:
            raise ValueError(
                f"GaitSchedulerConfig segment scales ({self.min_segment_scale!r}, "
                f"{self.max_segment_scale!r}): expected 0 < min <= 1 <= max"
            )
        if not 0.0 <= self.phase_correction_gain <= 1.0:
            raise ValueError(
                f"GaitSchedulerConfig.phase_correction_gain = "
                f"{self.phase_correction_gain!r}: expected in [0, 1]"
            )
        if self.default_transition_time < 0.0:
            raise ValueError(
                f"GaitSchedulerConfig.default_transition_time = "
                f"{self.default_transition_time!r}: expected >= 0 s"
            )


# ---------------------------------------------------------------------------------------
# Kernels (numba). State layout:
#   clock (6,): t, theta, transition start t0, transition time tau, period old, period new
#   fs (9, 4): elapsed, duration, time since contact became expected, offset old,
#              offset change, stance fraction old, stance fraction new, timing residual:
#              offset (cycles), swing scale
#   bs (4, 4) bool: scheduled contact, contact expected, touched down, forced late
#   st (4,) int64: ContactState
# ---------------------------------------------------------------------------------------

_T, _THETA, _T0, _TAU, _PER_OLD, _PER_NEW = range(6)
_EL, _DUR, _EXPT, _OFF_OLD, _OFF_DELTA, _SF_OLD, _SF_NEW, _OFF_RES, _SWING_RES = range(9)
_SCHED, _EXP, _TOUCH, _FORCED_LATE = range(4)
_PHASE, _SWING_PHASE, _STANCE_PHASE, _STANCE_DUR, _SWING_DUR, _T_IN_SWING, _T_TD, _T_LO = range(8)
_SWING, _STANCE, _EARLY, _LATE = 0, 1, 2, 3
_EPS_T = 1e-9

GAIT_PARAMS = np.dtype(
    [
        ("early_contact_min_phase", np.float64),
        ("late_contact_grace", np.float64),
        ("min_segment_scale", np.float64),
        ("max_segment_scale", np.float64),
        ("phase_correction_gain", np.float64),
    ],
    align=True,
)
"""The scheduler's constants as the compiled step reads them: a record with the
:class:`GaitSchedulerConfig` fields of the same names (built by :func:`gait_params`)."""


def gait_params(config: GaitSchedulerConfig) -> np.ndarray:
    """The (1,) :data:`GAIT_PARAMS` record of ``config``."""
    return param_record(GAIT_PARAMS, config)


class GaitClockState(NamedTuple):
    """The scheduler's state: preallocated arrays (layout above), updated in place by
    :func:`gait_step`."""

    clock: np.ndarray
    """(6,): t, θ, transition start, transition time, old period, new period."""
    segments: np.ndarray
    """(9, 4): elapsed, duration, time since contact became expected, offset old, offset
    change, stance fraction old, stance fraction new, and the gait-timing residual
    (:meth:`GaitScheduler.set_timing`): touchdown offset (cycles) and swing scale."""
    flags: np.ndarray
    """(4, 4) bool: scheduled contact, contact expected, touched down, forced late."""
    contact_state: np.ndarray
    """(4,) int64 :class:`ContactState` values."""
    outputs: np.ndarray
    """(8, 4): phase, swing phase, stance phase, stance duration, swing duration, time in
    swing, time to touchdown, time to lift-off."""
    control: np.ndarray
    """(4,) bool: the legs the force controller treats as stance."""
    estimate: np.ndarray
    """(4,) bool: ŝ, the contact estimate the step reads when told to."""

    @staticmethod
    def zeros() -> GaitClockState:
        return gait_clock_state()[0]


def gait_clock_state() -> tuple[GaitClockState, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A zero :class:`GaitClockState` and the arrays it is views of: the float64 fields
    (clock, segments, outputs) in one flat array, the bool ones (flags, control,
    estimate) in another, and ``contact_state``: the plain tuple a compiled tick takes
    (three arrays instead of seven; :func:`gait_views` restores the state)."""
    floats = np.zeros(6 + 36 + 32)
    bools = np.zeros(16 + 4 + 4, dtype=np.bool_)
    contact_state = np.zeros(4, dtype=np.int64)
    raw = (floats, bools, contact_state)
    return gait_views(raw), raw


@njit(cache=True)
def gait_views(raw):
    """The :class:`GaitClockState` of a scheduler's ``kernel_state`` (the arrays of
    :func:`gait_clock_state`), as views."""
    floats, bools, contact_state = raw
    return GaitClockState(
        floats[0:6],
        floats[6:42].reshape(9, 4),
        bools[0:16].reshape(4, 4),
        contact_state,
        floats[42:74].reshape(8, 4),
        bools[16:20],
        bools[20:24],
    )


@njit(cache=True)
def _wrap(x):
    """x mod 1 mapped to [-0.5, 0.5)."""
    return x - math.floor(x + 0.5)


@njit(cache=True)
def _blend(clock):
    tau = clock[_TAU]
    if tau > 0.0:
        s = (clock[_T] - clock[_T0]) / tau
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
    else:
        s = 1.0
    return s, clock[_PER_OLD] + s * (clock[_PER_NEW] - clock[_PER_OLD])


@njit(cache=True)
def _leg_timing(fs, i, s):
    """Leg ``i``'s touchdown offset and stance fraction at blend fraction ``s``, the
    gait-timing residual included: the offset moves by ``Δφ``, the swing is scaled by
    ``1 + k`` within the same period (the stance gives the swing its time). A zero
    residual gives the blended values to the bit (``x + 0.0`` and ``x − 0.0`` are x)."""
    off = fs[_OFF_OLD, i] + s * fs[_OFF_DELTA, i] + fs[_OFF_RES, i]
    sf = fs[_SF_OLD, i] + s * (fs[_SF_NEW, i] - fs[_SF_OLD, i])
    return off, sf - (1.0 - sf) * fs[_SWING_RES, i]


@njit(cache=True)
def _advance(h, clock, fs, bs, st, params, shat, mode):
    """Advance the schedule by ``h`` s; segment boundaries inside the step are handled at
    their exact times. ``mode`` 1: ``shat`` is the contact estimate; 0: no estimate
    (contacts happen as scheduled). Legs with the forced-late flag see no contact."""
    s, period = _blend(clock)
    rate = 1.0 / period
    theta = clock[_THETA]
    p = params[0]
    grace = p.late_contact_grace
    for i in range(4):
        off, sf = _leg_timing(fs, i, s)
        fs[_EL, i] += h
        if bs[_EXP, i]:
            fs[_EXPT, i] += h
        while fs[_EL, i] >= fs[_DUR, i] - _EPS_T:
            left = fs[_EL, i] - fs[_DUR, i]
            if left < 0.0:
                left = 0.0
            theta_b = theta + (h - left) * rate  # gait clock at the boundary
            if bs[_SCHED, i]:  # scheduled lift-off
                bs[_SCHED, i] = False
                bs[_EXP, i] = False
                bs[_TOUCH, i] = False
                bs[_FORCED_LATE, i] = False
                fs[_EXPT, i] = 0.0
                nominal = period * (1.0 - sf)
                err = _wrap(theta_b - off - sf)
                permanent = False
            else:  # scheduled touchdown
                bs[_SCHED, i] = True
                if not bs[_EXP, i]:
                    bs[_EXP, i] = True
                    fs[_EXPT, i] = left
                nominal = period * sf
                err = _wrap(theta_b - off)
                permanent = fs[_SF_NEW, i] >= 1.0
            if permanent:
                d = math.inf
            else:
                d = nominal - p.phase_correction_gain * err * period
                lo = p.min_segment_scale * nominal
                hi = p.max_segment_scale * nominal
                if d < lo:
                    d = lo
                elif d > hi:
                    d = hi
                if d < 1e-6:
                    d = 1e-6
            fs[_DUR, i] = d
            fs[_EL, i] = left
        # contact events
        if mode == 1:
            c = shat[i]
        else:
            c = bs[_EXP, i]
        if bs[_FORCED_LATE, i]:
            c = False
        if (
            (not bs[_SCHED, i])
            and (not bs[_EXP, i])
            and c
            and fs[_EL, i] >= p.early_contact_min_phase * fs[_DUR, i]
        ):
            bs[_EXP, i] = True  # early touchdown
            fs[_EXPT, i] = 0.0
        if bs[_EXP, i] and c:
            bs[_TOUCH, i] = True
        if not bs[_EXP, i]:
            st[i] = _SWING
        elif bs[_TOUCH, i] or fs[_EXPT, i] + _EPS_T < grace:
            st[i] = _STANCE if bs[_SCHED, i] else _EARLY
        else:
            st[i] = _LATE
    clock[_T] += h
    theta += h * rate
    clock[_THETA] = theta - math.floor(theta)


@njit(cache=True)
def _outputs(clock, fs, bs, st, out, control):
    s, period = _blend(clock)
    for i in range(4):
        sf = _leg_timing(fs, i, s)[1]
        dur = fs[_DUR, i]
        el = fs[_EL, i]
        if math.isinf(dur):
            ph = 0.5
        else:
            ph = el / dur
            if ph > 1.0:
                ph = 1.0
            elif ph < 0.0:
                ph = 0.0
        out[_PHASE, i] = ph
        if bs[_SCHED, i]:
            out[_STANCE_PHASE, i] = ph
            out[_SWING_PHASE, i] = 0.0
            out[_STANCE_DUR, i] = period * sf if math.isinf(dur) else dur
            out[_SWING_DUR, i] = period * (1.0 - sf)
            out[_T_IN_SWING, i] = 0.0
            out[_T_TD, i] = 0.0
            out[_T_LO, i] = math.inf if math.isinf(dur) else max(dur - el, 0.0)
        else:
            out[_STANCE_PHASE, i] = 0.0
            out[_SWING_PHASE, i] = ph
            out[_STANCE_DUR, i] = period * sf
            out[_SWING_DUR, i] = dur
            out[_T_IN_SWING, i] = el
            out[_T_TD, i] = max(dur - el, 0.0)
            out[_T_LO, i] = 0.0
        control[i] = bs[_EXP, i] and st[i] != _LATE


@njit(cache=True)
def gait_step(state, params, dt, use_estimate):
    """Advance the schedule of ``state`` (a :class:`GaitClockState`) by ``dt`` s and
    refresh its outputs; ``use_estimate``: apply the contact events of ``state.estimate``
    (else contacts follow the schedule, the ablation). ``params``: a (1,)
    :data:`GAIT_PARAMS` record."""
    _advance(
        dt,
        state.clock,
        state.segments,
        state.flags,
        state.contact_state,
        params,
        state.estimate,
        1 if use_estimate else 0,
    )
    _outputs(state.clock, state.segments, state.flags, state.contact_state, state.outputs, state.control)


@njit(cache=True)
def detector_inputs(state):
    """(s_φ, φ, stance duration, swing duration), (4,) views of ``state``'s outputs: the
    contact detector's gait-phase inputs (``controllers.contact.contact_step``)."""
    return state.flags[_SCHED], state.outputs[_PHASE], state.outputs[_STANCE_DUR], state.outputs[_SWING_DUR]


@njit(cache=True)
def swing_inputs(state):
    """(s_φ, stance phase, swing phase, swing duration, stance duration), (4,) views of
    ``state``'s outputs: what the leg stage reads (``controllers.swing``)."""
    o = state.outputs
    return state.flags[_SCHED], o[_STANCE_PHASE], o[_SWING_PHASE], o[_SWING_DUR], o[_STANCE_DUR]


@njit(cache=True)
def _predict(horizon, n_sub, dt, rem, clock, fs, bs, st, params, table):
    """Roll copies of the state forward with no estimate; row k = control contact at
    k · (n_sub · dt + rem) ahead."""
    shat = np.zeros(4, dtype=np.bool_)
    for i in range(4):
        table[0, i] = bs[_EXP, i] and st[i] != _LATE
    step = n_sub * dt + rem
    for k in range(1, horizon):
        if _blend(clock)[0] >= 1.0:
            # No blending: the rates are constant and boundaries are handled at their
            # exact times, so one step is the same as the sub-steps.
            _advance(step, clock, fs, bs, st, params, shat, 0)
        else:
            for _ in range(n_sub):
                _advance(dt, clock, fs, bs, st, params, shat, 0)
            if rem > 0.0:
                _advance(rem, clock, fs, bs, st, params, shat, 0)
        for i in range(4):
            table[k, i] = bs[_EXP, i] and st[i] != _LATE


# ---------------------------------------------------------------------------------------
# Scheduler
# ---------------------------------------------------------------------------------------


TIMING_OFFSET_MAX = 0.25
"""Largest gait-timing offset, cycles of the period: beyond a quarter cycle legs change
places in the footfall order, which is a change of gait (:meth:`GaitScheduler.set_gait`)."""


@njit(cache=True)
def _np_max(a, b):
    """``np.maximum`` of finite floats: ``a`` where it is larger, else ``b`` (on a tie of
    0.0 and -0.0, ``b``, as NumPy gives it)."""
    return a if a > b else b


@njit(cache=True)
def _np_min(a, b):
    """``np.minimum`` of finite floats: ``a`` where it is smaller, else ``b``."""
    return a if a < b else b


@njit(cache=True)
def _np_clip(x, lo, hi):
    """``np.clip`` of a finite float: ``x`` unless below ``lo`` (then ``lo``), then ``hi``
    unless below it (on ties of 0.0 and -0.0 the same zeros as NumPy's)."""
    x = lo if lo > x else x
    return x if x < hi else hi


@njit(cache=True)
def _fewest_in_stance(offsets, stance_fraction, min_gap):
    """Fewest legs in stance over the cycle of the steady gait of these touchdown offsets
    and stance fractions (cycles, (4,) each), exactly: the count between each pair of
    successive touchdowns and lift-offs, gaps shorter than ``min_gap`` cycles left out
    (when every gap is, at the first boundary)."""
    off = np.empty(4)
    sf = np.empty(4)
    b = np.empty(8)
    for i in range(4):
        off[i] = offsets[i] % 1.0
        sf[i] = _np_min(stance_fraction[i], 1.0)
        b[i] = off[i]
        b[4 + i] = (off[i] + sf[i]) % 1.0
    b = np.sort(b)
    fewest = 4
    found = False
    for j in range(8):
        gap = (b[j + 1] if j < 7 else b[0] + 1.0) - b[j]
        if gap >= min_gap:
            found = True
            fewest = min(fewest, _in_stance_at((b[j] + 0.5 * gap) % 1.0, off, sf))
    return fewest if found else _in_stance_at(b[0], off, sf)


@njit(cache=True)
def _in_stance_at(theta, off, sf):
    """Legs in stance at cycle phase ``theta`` of the steady gait (``off``, ``sf``)."""
    n = 0
    for i in range(4):
        if (theta - off[i]) % 1.0 < sf[i]:
            n += 1
    return n


@njit(cache=True)
def _stance_min(horizon, dt, clock, fs, bs, st, params, off_res, swing_res):
    """Fewest legs in control contact over ``contact_table(horizon, dt)`` (the scheduler's
    own step, ``dt``) of the state with the timing residual (``off_res``, ``swing_res``)
    in place of the held one; the state is not changed."""
    fs = fs.copy()
    fs[_OFF_RES] = off_res
    fs[_SWING_RES] = swing_res
    bs = bs.copy()
    for i in range(4):
        bs[_FORCED_LATE, i] = st[i] == _LATE
    table = np.zeros((horizon, 4), dtype=np.bool_)
    _predict(horizon, 1, dt, 0.0, clock.copy(), fs, bs, st.copy(), params, table)
    fewest = 4
    for k in range(horizon):
        n = 0
        for i in range(4):
            n += table[k, i]
        fewest = min(fewest, n)
    return fewest


@njit(cache=True)
def _apply_timing_kernel(d_req, k_req, clock, fs, bs, st, params, dt, need):
    """:meth:`GaitScheduler._apply_timing` in one compiled call: the request (Δφ
    ``d_req``, k ``k_req``) clipped to ±:data:`TIMING_OFFSET_MAX` and the swing scale
    limits (:meth:`GaitScheduler.swing_scale_limits`), then, where ``need`` (the gait's
    fewest legs in stance) is not 0, shrunk (× 1, 1/2, 1/4, then 0) until the steady gait
    (:func:`_fewest_in_stance`) and the predicted schedule over three periods (and the
    blend left) keep ``need`` legs in stance, or as many as the schedule without it has
    if that is fewer. Writes the residual in use into ``fs``; returns the clamps.

    The schedule without the residual is only predicted when it decides: a residual
    that keeps the gait's own ``need`` keeps every smaller one (the same result, one
    1.5 s prediction less on most calls)."""
    p = params[0]
    lo_scale, hi_scale = p["min_segment_scale"] - 1.0, p["max_segment_scale"] - 1.0
    d = np.empty(4)
    k = np.empty(4)
    clamps = 0
    nonzero = False
    for i in range(4):
        sf = _np_min(fs[_SF_OLD, i], fs[_SF_NEW, i])
        lo = hi = 0.0
        if sf < 1.0:
            r = sf / (1.0 - sf)
            lo = _np_max(lo_scale, -hi_scale * r)
            hi = _np_min(hi_scale, (1.0 - p["min_segment_scale"]) * r)
        d[i] = _np_clip(d_req[i], -TIMING_OFFSET_MAX, TIMING_OFFSET_MAX)
        k[i] = _np_clip(k_req[i], lo, hi)
        clamps += (d[i] != d_req[i]) + (k[i] != k_req[i])
        nonzero = nonzero or d[i] != 0.0 or k[i] != 0.0
    if need == 0 or not nonzero:
        fs[_OFF_RES] = d
        fs[_SWING_RES] = k
        return clamps
    period = clock[_PER_NEW] if clock[_PER_NEW] > clock[_PER_OLD] else clock[_PER_OLD]
    left = clock[_T0] + clock[_TAU] - clock[_T]
    horizon = int(math.ceil((3.0 * period + (left if left > 0.0 else 0.0)) / dt))
    zeros = np.zeros(4)
    target_off = fs[_OFF_OLD] + fs[_OFF_DELTA]
    target_sf = fs[_SF_NEW].copy()
    min_gap = dt / period
    need_gait = need
    need = -1  # the schedule without the residual, not predicted yet
    for alpha in (1.0, 0.5, 0.25):
        off_res, swing_res = alpha * d, alpha * k
        steady = _fewest_in_stance(target_off + off_res, target_sf - (1.0 - target_sf) * alpha * k, min_gap)
        if need < 0 and steady >= need_gait:
            fewest = _stance_min(horizon, dt, clock, fs, bs, st, params, off_res, swing_res)
            if fewest < need_gait:
                need = min(need_gait, _stance_min(horizon, dt, clock, fs, bs, st, params, zeros, zeros))
            if fewest >= need_gait or fewest >= need:
                fs[_OFF_RES] = off_res
                fs[_SWING_RES] = swing_res
                return clamps + (alpha < 1.0)
            continue
        if need < 0:
            need = min(need_gait, _stance_min(horizon, dt, clock, fs, bs, st, params, zeros, zeros))
        if steady >= need and _stance_min(horizon, dt, clock, fs, bs, st, params, off_res, swing_res) >= need:
            fs[_OFF_RES] = off_res
            fs[_SWING_RES] = swing_res
            return clamps + (alpha < 1.0)
    fs[_OFF_RES] = 0.0
    fs[_SWING_RES] = 0.0
    return clamps + 1


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class GaitScheduler:
    """Event-based gait FSM with an independent phase per leg, paper Sec. III-A.

    ``step(contact_estimate)`` advances by ``dt`` and applies early/late touchdown
    events (module docstring). Outputs are read-only views of internal buffers updated in
    place by every call (copy them to keep a value):

    ========================  =====================================================
    ``scheduled_contact``     s_φ (4,) bool, the nominal plan
    ``contact_state``         (4,) int64 :class:`ContactState` values
    ``control_contact``       (4,) bool: legs the force controller treats as stance
                              (scheduled or early contact, minus late contact)
    ``phase``                 (4,) φ within the current scheduled segment (0.5 for a
                              leg in permanent stance)
    ``stance_phase``          (4,) φ if in scheduled stance else 0 (eq. 10)
    ``swing_phase``           (4,) φ if in scheduled swing else 0 (eq. 11, swing
                              trajectory)
    ``stance_duration``       (4,) s: the current stance if in stance, else the
                              nominal next one; T_cφ of eq. (6). A leg in permanent
                              stance reports the gait period.
    ``swing_duration``        (4,) s: the current swing if in swing, else the nominal
                              next one (0 in a standing gait)
    ``time_in_swing``         (4,) s since scheduled lift-off (0 in stance)
    ``time_to_touchdown``     (4,) s to the scheduled touchdown (0 in stance)
    ``time_to_liftoff``       (4,) s to the scheduled lift-off (0 in swing, inf in a
                              permanent stance)
    ========================  =====================================================

    The robot starts standing on its four feet: with a moving gait, each leg lifts off
    at its first scheduled lift-off after ``θ = 0`` (a leg scheduled in swing at t = 0
    stays down until then). A foot not seen in contact within the grace time after a
    reset becomes ``LATE_CONTACT`` (a robot dropped from a small height searches for the
    ground).
    """

    def __init__(
        self, gait: str | Gait = "stand", dt: float = 0.001, config: GaitSchedulerConfig | None = None
    ):
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r}: expected a finite number > 0 s")
        self.dt = dt
        self.config = config or GaitSchedulerConfig()
        if not isinstance(self.config, GaitSchedulerConfig):
            raise ValueError(f"config = {config!r}: expected a GaitSchedulerConfig")
        self.params = gait_params(self.config)
        """The (1,) :data:`GAIT_PARAMS` record the compiled step reads."""
        self.state, self.kernel_state = gait_clock_state()
        """The :class:`GaitClockState` that :func:`gait_step` updates, and the arrays it
        views, as a compiled tick takes them (:func:`gait_views`)."""
        st = self.state
        self._clock, self._fs, self._bs, self._st = st.clock, st.segments, st.flags, st.contact_state
        self._out, self._control, self._shat = st.outputs, st.control, st.estimate
        self._views = {
            "scheduled_contact": _readonly(self._bs[_SCHED]),
            "contact_state": _readonly(self._st),
            "control_contact": _readonly(self._control),
        }
        for name, row in (
            ("phase", _PHASE),
            ("swing_phase", _SWING_PHASE),
            ("stance_phase", _STANCE_PHASE),
            ("stance_duration", _STANCE_DUR),
            ("swing_duration", _SWING_DUR),
            ("time_in_swing", _T_IN_SWING),
            ("time_to_touchdown", _T_TD),
            ("time_to_liftoff", _T_LO),
        ):
            self._views[name] = _readonly(self._out[row])
        self.reset(gait)

    # --- state -------------------------------------------------------------------------
    def reset(self, gait: str | Gait | None = None) -> None:
        """Start again at t = 0, θ = 0, all four feet on the ground, in ``gait``
        (default: the current target gait)."""
        g = get_gait(gait) if gait is not None else self._gait
        self._gait = g
        self._clock[:] = (0.0, 0.0, 0.0, 0.0, g.period, g.period)
        fs, bs = self._fs, self._bs
        fs[:] = 0.0
        bs[:] = False
        fs[_OFF_OLD] = g.offsets
        fs[_SF_OLD] = g.stance_fraction
        fs[_SF_NEW] = g.stance_fraction
        bs[_SCHED] = True
        bs[_EXP] = True
        bs[_TOUCH] = False  # the first estimate (or the grace time) settles it
        fs[_EXPT] = 0.0
        for i in range(4):
            self._plant_until_next_liftoff(i, g)
        self._st[:] = int(ContactState.STANCE)
        self._timing_request = (np.zeros(4), np.zeros(4))
        self.timing_clamps = 0
        """Gait-timing clamps since reset (:meth:`set_timing`)."""
        self._refresh()

    def _plant_until_next_liftoff(self, i: int, g: Gait) -> None:
        """Leg ``i`` is on the ground: keep it there until its next scheduled lift-off in
        ``g`` (for ever if ``g`` keeps it in stance)."""
        sf = g.stance_fraction[i]
        if sf >= 1.0:
            self._fs[_DUR, i] = math.inf
            self._fs[_EL, i] = 0.0
            return
        remaining = ((g.offsets[i] + sf - self._clock[_THETA]) % 1.0) * g.period
        if remaining < _EPS_T * 10:
            remaining += g.period
        nominal = g.period * sf
        if remaining <= nominal:  # inside its scheduled stance: natural phase
            self._fs[_DUR, i] = nominal
            self._fs[_EL, i] = nominal - remaining
        else:  # scheduled in swing now: hold the foot down until the next lift-off
            self._fs[_DUR, i] = remaining
            self._fs[_EL, i] = 0.0

    def _refresh(self) -> None:
        _outputs(self._clock, self._fs, self._bs, self._st, self._out, self._control)

    def step(self, contact_estimate: np.ndarray | None = None) -> None:
        """Advance by ``dt`` and apply contact events from ``contact_estimate`` (ŝ, (4,)
        bool, legs FR, FL, HR, HL). ``None``: no estimate, contacts follow the schedule
        (the ablation without contact detection)."""
        if contact_estimate is not None:
            shat = np.asarray(contact_estimate)
            if shat.shape != (4,):
                raise ValueError(f"contact_estimate shape {shat.shape}: expected (4,) bool (FR, FL, HR, HL)")
            if shat.dtype != np.bool_:
                if not np.all(np.isfinite(shat)):
                    raise ValueError(f"contact_estimate = {contact_estimate!r}: expected finite booleans")
                shat = shat != 0
            self._shat[:] = shat
        gait_step(self.state, self.params, self.dt, contact_estimate is not None)

    # --- gait changes --------------------------------------------------------------------
    def set_gait(self, gait: str | Gait, transition_time: float | None = None) -> None:
        """Change to ``gait`` smoothly over ``transition_time`` s (default
        ``config.default_transition_time``; 0 switches the targets at once, legs still
        re-phase only at their segment boundaries). Setting the current gait again does
        nothing."""
        g = get_gait(gait)
        tau = self.config.default_transition_time if transition_time is None else transition_time
        try:
            tau = float(tau)
        except (TypeError, ValueError):
            raise ValueError(f"transition_time = {transition_time!r}: expected a number >= 0 s") from None
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"transition_time = {transition_time!r}: expected a number >= 0 s")
        if g == self._gait:
            return
        clock, fs, bs = self._clock, self._fs, self._bs
        s, period_now = _blend(clock)
        off_now = (fs[_OFF_OLD] + s * fs[_OFF_DELTA]) % 1.0
        sf_now = fs[_SF_OLD] + s * (fs[_SF_NEW] - fs[_SF_OLD])
        new_off = np.array(g.offsets)
        new_sf = np.array(g.stance_fraction)
        permanent_now = bs[_SCHED] & np.isinf(fs[_DUR])
        delta = new_off - off_now
        delta -= np.floor(delta + 0.5)
        delta[delta < -0.5 + 1e-9] += 1.0  # ties: delay the leg rather than hurry it
        self._gait = g
        fs[_OFF_OLD] = np.where(permanent_now, new_off, off_now)
        fs[_OFF_DELTA] = np.where(permanent_now, 0.0, delta)
        fs[_SF_OLD] = np.where(permanent_now, new_sf, sf_now)
        fs[_SF_NEW] = new_sf
        clock[_PER_OLD] = g.period if np.all(permanent_now) else period_now
        clock[_PER_NEW] = g.period
        clock[_T0] = clock[_T]
        clock[_TAU] = tau
        if np.all(permanent_now):
            clock[_TAU] = 0.0
        for i in range(4):
            if permanent_now[i]:
                self._plant_until_next_liftoff(i, g)
            elif new_sf[i] >= 1.0 and bs[_SCHED, i]:
                fs[_DUR, i] = math.inf  # going to stand: stay down
        if self._timing_request[0].any() or self._timing_request[1].any() or fs[_OFF_RES:].any():
            self.timing_clamps += self._apply_timing()  # the new gait's limits and rules
        self._refresh()

    def safe_transition_time(self, gait: str | Gait) -> float:
        """The transition time for a change to ``gait``: the default, unless the predicted
        schedule (no contact events) would then have fewer legs in stance at some instant
        than both gaits have in steady running (blending periods, offsets and stance
        fractions can line up badly: trot → walk over 1 s leaves one leg on the ground for
        0.2 s); then the first of 0.5, 2, 1.5 and 0 times the default that keeps them."""
        g = get_gait(gait)
        if g == self._gait:
            return self.config.default_transition_time
        need = min(self._gait.min_stance_legs, g.min_stance_legs)
        tau0 = self.config.default_transition_time
        if need == 0:
            return tau0
        dt = 0.005
        horizon = int(math.ceil((2.0 * tau0 + 3.0 * max(g.period, self._gait.period)) / dt))
        for tau in (tau0, 0.5 * tau0, 2.0 * tau0, 1.5 * tau0, 0.0):
            trial = GaitScheduler.__new__(GaitScheduler)
            trial.__dict__.update(self.__dict__)
            trial.state, trial.kernel_state = gait_clock_state()
            t = trial.state
            for mine, copy in zip(self.state, t, strict=True):
                copy[...] = mine
            trial._clock, trial._fs, trial._bs, trial._st = t.clock, t.segments, t.flags, t.contact_state
            trial._out, trial._control, trial._shat = t.outputs, t.control, t.estimate
            trial.set_gait(g, transition_time=tau)
            if int(trial.contact_table(horizon, dt).sum(axis=1).min()) >= need:
                return tau
        return tau0

    # --- gait-timing residual ------------------------------------------------------------
    def set_timing(self, phase_offsets, swing_scale) -> int:
        """Hold a gait-timing residual (a learned policy's; module docstring, "Gait-timing
        residual") until the next call: per leg (FR, FL, HR, HL) ``phase_offsets`` Δφ in
        cycles of the period added to the touchdown offset (positive: later) and
        ``swing_scale`` k, the swing lasting ``1 + k`` times nominal within the same
        period. Each leg takes it up at its next segment boundary, through the re-phasing
        rule; :meth:`contact_table` predicts with it. Clamped to the scheduler's rules:
        |Δφ| ≤ :data:`TIMING_OFFSET_MAX`, k within :meth:`swing_scale_limits`, and then,
        for a gait without a flight phase, shrunk (× 1/2, 1/4, then 0) until the
        predicted schedule over three periods and the steady gait it converges to keep as
        many legs in stance as the gait does (fewer only where the schedule without it
        already has fewer, after contact events). Returns the clamps: one per entry
        clipped, one for a shrink; :attr:`timing_clamps` counts them since reset. Zeros
        leave the schedule bit for bit as without a residual. A gait change re-applies
        the held request under the new gait's limits."""
        d = _four_array(phase_offsets, "phase_offsets")
        k = _four_array(swing_scale, "swing_scale")
        self._timing_request = (d, k)
        if not (d.any() or k.any() or self._fs[_OFF_RES:].any()):
            return 0  # nothing held, nothing asked: the schedule is untouched
        clamps = self._apply_timing()
        self.timing_clamps += clamps
        self._refresh()
        return clamps

    def swing_scale_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) swing scale k per leg: both the swing ``(1 + k) T (1 − sf)``
        and the stance that gives it its time, ``T sf − k T (1 − sf)``, stay within
        ``[min_segment_scale, max_segment_scale]`` of nominal (the re-phasing rule's
        range), at the smaller stance fraction of a transition's two ends; 0 for a leg in
        stance for good (no swing to scale)."""
        cfg = self.config
        sf = np.minimum(self._fs[_SF_OLD], self._fs[_SF_NEW])
        moving = sf < 1.0
        r = np.where(moving, sf, 0.0) / np.where(moving, 1.0 - sf, 1.0)
        lo = np.maximum(cfg.min_segment_scale - 1.0, -(cfg.max_segment_scale - 1.0) * r)
        hi = np.minimum(cfg.max_segment_scale - 1.0, (1.0 - cfg.min_segment_scale) * r)
        return np.where(moving, lo, 0.0), np.where(moving, hi, 0.0)

    @property
    def timing_residual(self) -> tuple[np.ndarray, np.ndarray]:
        """The gait-timing residual in use (after the clamps): (Δφ, k), copies."""
        return self._fs[_OFF_RES].copy(), self._fs[_SWING_RES].copy()

    def _apply_timing(self) -> int:
        """Write the held request, clamped (:meth:`set_timing`), into the state; returns
        the clamps (one compiled call, ``_apply_timing_kernel``)."""
        d_req, k_req = self._timing_request
        return _apply_timing_kernel(
            d_req,
            k_req,
            self._clock,
            self._fs,
            self._bs,
            self._st,
            self.params,
            self.dt,
            self._gait.min_stance_legs,
        )

    # --- MPC contact table -----------------------------------------------------------------
    def contact_table(self, horizon: int, dt_mpc: float, out: np.ndarray | None = None) -> np.ndarray:
        """Predicted ``control_contact`` at ``k · dt_mpc`` ahead, k = 0 … horizon − 1,
        shape (horizon, 4) bool; row 0 is now.

        Prediction assumes no further events: future touchdowns and lift-offs happen as
        scheduled (including the blending of a gait transition in progress), a leg in
        early contact stays in contact until its scheduled lift-off, and a leg now in
        ``LATE_CONTACT`` is predicted in swing until its scheduled lift-off (its
        touchdown time is unknown), then nominal. The state is rolled forward with
        the scheduler's own step (in sub-steps of ``dt``, plus a remainder when ``dt_mpc``
        is not a multiple of it, while a transition blends; in whole ``dt_mpc`` steps
        otherwise, which is exact), so the table equals stepping forward.
        """
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon = {horizon!r}: expected an integer >= 1")
        dt_mpc = float(dt_mpc)
        if not (math.isfinite(dt_mpc) and dt_mpc > 0.0):
            raise ValueError(f"dt_mpc = {dt_mpc!r}: expected a finite number > 0 s")
        n_sub = int(math.floor(dt_mpc / self.dt + 1e-9))
        rem = dt_mpc - n_sub * self.dt
        if rem < 1e-12:
            rem = 0.0
        if out is None:
            out = np.zeros((horizon, 4), dtype=np.bool_)
        elif out.shape != (horizon, 4) or out.dtype != np.bool_:
            raise ValueError(f"out: shape {out.shape} dtype {out.dtype}: expected ({horizon}, 4) bool")
        bs = self._bs.copy()
        bs[_FORCED_LATE] = self._st == _LATE
        _predict(
            int(horizon),
            n_sub,
            self.dt,
            rem,
            self._clock.copy(),
            self._fs.copy(),
            bs,
            self._st.copy(),
            self.params,
            out,
        )
        return out

    # --- outputs ----------------------------------------------------------------------------
    @property
    def gait(self) -> Gait:
        """The target gait (the one last set)."""
        return self._gait

    @property
    def time(self) -> float:
        """s since reset."""
        return float(self._clock[_T])

    @property
    def gait_phase(self) -> float:
        """Global gait clock θ ∈ [0, 1)."""
        return float(self._clock[_THETA])

    @property
    def in_transition(self) -> bool:
        """True while period, offsets and stance fractions are still blending."""
        return _blend(self._clock)[0] < 1.0

    @property
    def scheduled_contact(self) -> np.ndarray:
        return self._views["scheduled_contact"]

    @property
    def contact_state(self) -> np.ndarray:
        return self._views["contact_state"]

    @property
    def control_contact(self) -> np.ndarray:
        return self._views["control_contact"]

    @property
    def phase(self) -> np.ndarray:
        return self._views["phase"]

    @property
    def stance_phase(self) -> np.ndarray:
        return self._views["stance_phase"]

    @property
    def swing_phase(self) -> np.ndarray:
        return self._views["swing_phase"]

    @property
    def stance_duration(self) -> np.ndarray:
        return self._views["stance_duration"]

    @property
    def swing_duration(self) -> np.ndarray:
        return self._views["swing_duration"]

    @property
    def time_in_swing(self) -> np.ndarray:
        return self._views["time_in_swing"]

    @property
    def time_to_touchdown(self) -> np.ndarray:
        return self._views["time_to_touchdown"]

    @property
    def time_to_liftoff(self) -> np.ndarray:
        return self._views["time_to_liftoff"]
