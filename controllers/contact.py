"""Probabilistic contact detection, paper Sec. III-A and its ref. [11] (Bledt et al.,
ICRA 2018, "Contact model fusion for event-based locomotion in unstructured terrains").

"A contact detection algorithm probabilistically fuses encoder measurements, estimated
force, and expected gait phase to estimate the likelihood that each leg is in contact"
(Sec. III-A). Per leg, three contact models are fused:

(a) **Gait phase** (the prediction). With ``s_φ`` the scheduled contact and ``φ`` the
    phase within the current scheduled segment, the prior probability of contact is the
    pair of Gaussian CDFs of the paper's eq. (10)–(12) around the nominal touchdown and
    lift-off instants::

        π = ½ [erf(φ / (σ_c0 √2)) + erf((1 − φ) / (σ_c1 √2))]              if s_φ = 1
        π = ½ [2 + erf(−φ / (σ_s0 √2)) + erf((φ − 1) / (σ_s1 √2))]          if s_φ = 0

    π ≈ 1 mid-stance, ≈ 0 mid-swing and ½ at the scheduled transitions.

(b) **Foot height** (a measurement). ``z`` is the foot's estimated height above the
    locally estimated ground (the caller subtracts the ground model, e.g. the plane of
    eq. (16)). A foot at the ground is likely in contact, one above or below it is not:
    ``P(c | z) = exp(−z² / (2 σ_z²))`` (a Gaussian likelihood around 0, scaled to 1).

(c) **Foot force** (a measurement). ``f`` is the normal ground reaction force estimated
    from the joint torques (:func:`estimate_foot_forces`); contact is likely once it
    exceeds the loads a swinging leg produces: ``P(c | f) = ½ [1 + erf((f − μ_f) /
    (σ_f √2))]``.

Fusion (one scalar Kalman update per leg, each tick). The state is the contact
probability ``x``. Prediction: ``x̄ = π`` with variance ``Σ_φ``. Measurements
``y = (P(c | z), P(c | f))ᵀ = C x + v``, ``C = (1, 1)ᵀ``, ``v ~ N(0, diag(Σ_z, Σ_f))``.
The update ``x = x̄ + K (y − C x̄)``, ``K = Σ_φ Cᵀ (C Σ_φ Cᵀ + R)⁻¹`` is, in information
form,

    x = (π / Σ_φ + P(c|z) / Σ_z + P(c|f) / Σ_f) / (1 / Σ_φ + 1 / Σ_z + 1 / Σ_f),

a convex combination of three numbers in [0, 1], so ``x ∈ [0, 1]``. The prior carries no
memory (the phase model *is* the prediction); temporal robustness comes from the boolean
estimate ``ŝ``, which switches on when ``x ≥ contact_on`` and off when
``x ≤ contact_off`` (hysteresis), each for ``confirm_ticks`` consecutive updates.

The default variances make force the strongest cue (so a foot landing on a stair, 18 cm
above the assumed ground, is still seen), while phase and height together keep a loaded-
then-unloading stance foot in contact, and neither phase nor height alone can switch a
contact on or keep an airborne foot down.

Events (compare ŝ with s_φ, ref. [11]):

* ``early_touchdown``: ŝ = 1 during a scheduled swing, at least ``liftoff_blanking`` s
  after the scheduled lift-off (the foot is still on the ground for a moment after it);
* ``late_touchdown``: s_φ = 1 but ŝ = 0, at least ``late_grace`` s after the scheduled
  touchdown, and no contact seen yet in this contact period (a contact that fades just
  before lift-off is not late).

The scheduler (``controllers.gait``) takes ŝ and applies its own acceptance rules; the
two event flags here are for logging and the swing controller.

Legs FR, FL, HR, HL. Forces in N, heights in m, times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "CONTACT_PARAMS",
    "ContactDetectorConfig",
    "ContactDetectorState",
    "contact_detector_state",
    "contact_params",
    "contact_step",
    "contact_views",
    "ContactEstimate",
    "ContactDetector",
    "estimate_foot_forces",
    "phase_contact_prior",
]


@dataclass(frozen=True)
class ContactDetectorConfig:
    """Contact detector tuning. Ref. [11] gives the model forms but no numbers for this
    robot; each default is our own choice, with the reason beside it."""

    enabled: bool = True
    """False: pass the schedule through (ablation): ŝ = s_φ, probability = s_φ (0 or 1),
    no events; the three model probabilities are still computed and reported."""
    sigma_stance_start: float = 0.05
    """σ_c0 of the phase prior, in phase units (eq. 10's form): 0.05 of a 0.25 s trot
    stance is 12.5 ms, about the spread of touchdown times at 1 kHz."""
    sigma_stance_end: float = 0.05
    """σ_c1, phase units."""
    sigma_swing_start: float = 0.05
    """σ_s0, phase units (eq. 11's form)."""
    sigma_swing_end: float = 0.05
    """σ_s1, phase units."""
    height_sigma: float = 0.02
    """σ_z, m: stance foot heights from the state estimator are good to a few mm; a
    swinging foot is 6 cm up at apex (REFERENCE.md), where P(c | z) ≈ 0.01."""
    force_mean: float = 50.0
    """μ_f, N: P(c | f) = ½ here. Above what a swing leg's tracking and inertia make
    appear at the foot (~0.7 kg of links, ≲ 30 N), below the ~110 N per foot of a 45 kg
    robot standing on four legs."""
    force_sigma: float = 15.0
    """σ_f, N."""
    prior_variance: float = 0.25
    """Σ_φ of the prediction."""
    height_variance: float = 0.25
    """Σ_z of the height measurement."""
    force_variance: float = 0.06
    """Σ_f of the force measurement: about 4× the weight of each of the other two, so
    that force alone (x ≈ 0.68) switches contact on."""
    contact_on: float = 0.6
    """x at or above which ŝ switches on. Phase and height together give at most
    0.32: they cannot make a contact without force."""
    contact_off: float = 0.3
    """x at or below which ŝ switches off. Mid-stance with no force, phase and height
    still give 0.32 (> 0.3): a foot on the ground stays in contact as its load fades; an
    airborne foot in scheduled stance (phase only) gives 0.16 and drops out."""
    confirm_ticks: int = 2
    """Consecutive updates beyond a threshold needed to switch ŝ: 2 ms at 1 kHz rejects
    one-sample torque spikes."""
    liftoff_blanking: float = 0.03
    """s after the scheduled lift-off during which contact is not reported as early (the
    foot stays on the ground until it is unloaded and lifted)."""
    late_grace: float = 0.01
    """s after the scheduled touchdown before a missing contact is reported as late
    (the same as the scheduler's ``late_contact_grace``)."""

    def __post_init__(self) -> None:
        for name in (
            "sigma_stance_start",
            "sigma_stance_end",
            "sigma_swing_start",
            "sigma_swing_end",
            "height_sigma",
            "force_sigma",
            "prior_variance",
            "height_variance",
            "force_variance",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ContactDetectorConfig.{name} = {v!r}: expected a finite number > 0")
        for name in ("force_mean", "liftoff_blanking", "late_grace"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"ContactDetectorConfig.{name} = {v!r}: expected a finite number")
        if self.liftoff_blanking < 0 or self.late_grace < 0:
            raise ValueError(
                f"ContactDetectorConfig: liftoff_blanking = {self.liftoff_blanking!r},"
                f" late_grace = {self.late_grace!r}: expected >= 0 s"
            )
        if not 0.0 <= self.contact_off < self.contact_on <= 1.0:
            raise ValueError(
                f"ContactDetectorConfig thresholds (contact_off, contact_on) = "
                f"({self.contact_off!r}, {self.contact_on!r}): expected "
                f"0 <= off < on <= 1"
            )
        if (
            isinstance(self.confirm_ticks, bool)
            or not isinstance(self.confirm_ticks, int)
            or self.confirm_ticks < 1
        ):
            raise ValueError(
                f"ContactDetectorConfig.confirm_ticks = {self.confirm_ticks!r}: expected an integer >= 1"
            )


class ContactEstimate(NamedTuple):
    """One update of :class:`ContactDetector`; fresh arrays, (4,) each, legs FR, FL, HR, HL."""

    probability: np.ndarray
    """Fused contact probability x ∈ [0, 1]."""
    contact: np.ndarray
    """ŝ, bool (thresholds with hysteresis)."""
    early_touchdown: np.ndarray
    """bool: ŝ = 1 in a scheduled swing (after the lift-off blanking)."""
    late_touchdown: np.ndarray
    """bool: s_φ = 1, ŝ = 0, past the grace time, no contact yet in this stance."""
    phase_prior: np.ndarray
    """π, the gait-phase prediction."""
    height_probability: np.ndarray
    """P(c | z)."""
    force_probability: np.ndarray
    """P(c | f)."""


# --- kernels ------------------------------------------------------------------------------

_SQRT2 = math.sqrt(2.0)


@njit(cache=True)
def _prior(sched, phi, sc0, sc1, ss0, ss1):
    if sched:
        return 0.5 * (math.erf(phi / (sc0 * _SQRT2)) + math.erf((1.0 - phi) / (sc1 * _SQRT2)))
    return 0.5 * (2.0 + math.erf(-phi / (ss0 * _SQRT2)) + math.erf((phi - 1.0) / (ss1 * _SQRT2)))


@njit(cache=True)
def _check_inputs(sched, phase, t_st, t_sw, height, force):
    """0 if the numeric inputs are valid, else 1 + the index of the first bad argument
    (``scheduled_contact`` is checked by the caller)."""
    for i in range(4):
        if not (phase[i] >= -1e-9 and phase[i] <= 1.0 + 1e-9):
            return 2
        if not (math.isfinite(t_st[i]) and t_st[i] >= 0.0):
            return 3
        if not (math.isfinite(t_sw[i]) and t_sw[i] >= 0.0):
            return 4
        if not math.isfinite(height[i]):
            return 5
        if not math.isfinite(force[i]):
            return 6
    return 0


CONTACT_PARAMS = np.dtype(
    [
        ("sigma_stance_start", np.float64),
        ("sigma_stance_end", np.float64),
        ("sigma_swing_start", np.float64),
        ("sigma_swing_end", np.float64),
        ("height_sigma", np.float64),
        ("force_mean", np.float64),
        ("force_sigma", np.float64),
        ("prior_weight", np.float64),
        ("height_weight", np.float64),
        ("force_weight", np.float64),
        ("contact_on", np.float64),
        ("contact_off", np.float64),
        ("confirm_ticks", np.int64),
        ("liftoff_blanking", np.float64),
        ("late_grace", np.float64),
    ],
    align=True,
)
"""The detector's constants as the compiled fusion reads them (a record with named
fields, built once by :func:`contact_params`): the config's values, with the three
variances as their inverses (information weights 1/Σ_φ, 1/Σ_z, 1/Σ_f)."""


def contact_params(config: ContactDetectorConfig) -> np.ndarray:
    """The (1,) :data:`CONTACT_PARAMS` record of ``config``."""
    c = config
    prm = np.zeros(1, dtype=CONTACT_PARAMS)
    r = prm[0]
    for name in (
        "sigma_stance_start",
        "sigma_stance_end",
        "sigma_swing_start",
        "sigma_swing_end",
        "height_sigma",
        "force_mean",
        "force_sigma",
        "contact_on",
        "contact_off",
        "confirm_ticks",
        "liftoff_blanking",
        "late_grace",
    ):
        r[name] = getattr(c, name)
    r["prior_weight"] = 1.0 / c.prior_variance
    r["height_weight"] = 1.0 / c.height_variance
    r["force_weight"] = 1.0 / c.force_variance
    return prm


# Rows of ``ContactDetectorState.fused`` and ``.flags`` (the last update's outputs).
_X, _PRIOR, _PZ, _PF = range(4)
_SHAT, _EARLY, _LATE = range(3)


class ContactDetectorState(NamedTuple):
    """The detector's state: preallocated arrays, updated in place by :func:`contact_step`."""

    initialised: np.ndarray
    """(1,) bool: ŝ has been initialised (from x ≥ ½ at the first update after a reset)."""
    enabled: np.ndarray
    """(1,) bool: fusing (False: the schedule passes through, ``config.enabled=False``)."""
    shat: np.ndarray
    """(4,) bool: ŝ, the hysteresis state."""
    counter: np.ndarray
    """(4,) int64: consecutive updates beyond the switching threshold."""
    touched: np.ndarray
    """(4,) bool: contact seen in the current contact period."""
    prev_sched: np.ndarray
    """(4,) bool: s_φ at the last update."""
    fused: np.ndarray
    """(4, 4) float: rows x, π, P(c | z), P(c | f) of the last update."""
    flags: np.ndarray
    """(3, 4) bool: rows ŝ, early touchdown, late touchdown of the last update."""

    @staticmethod
    def zeros(enabled: bool = True) -> ContactDetectorState:
        return contact_detector_state(enabled)[0]


def contact_detector_state(
    enabled: bool = True,
) -> tuple[ContactDetectorState, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A zero :class:`ContactDetectorState` (``enabled`` set) and the arrays it is views
    of: the bool fields (initialised, enabled, ŝ, touched, s_φ at the last update, flags)
    in one flat array, then ``counter`` and ``fused``: the plain tuple a compiled tick
    takes (three arrays instead of eight; :func:`contact_views` restores the state)."""
    raw = (np.zeros(1 + 1 + 4 + 4 + 4 + 12, dtype=np.bool_), np.zeros(4, dtype=np.int64), np.zeros((4, 4)))
    state = contact_views(raw)
    state.enabled[0] = bool(enabled)
    return state, raw


@njit(cache=True)
def contact_views(raw):
    """The :class:`ContactDetectorState` of :func:`contact_detector_state`'s arrays, as
    views."""
    bools, counter, fused = raw
    return ContactDetectorState(
        bools[0:1],
        bools[1:2],
        bools[2:6],
        counter,
        bools[6:10],
        bools[10:14],
        fused,
        bools[14:26].reshape(3, 4),
    )


@njit(cache=True)
def contact_step(state, params, sched_in, phase, t_st, t_sw, height, force):
    """One update of the detector (module docstring: the three models, their fusion and
    the events) into ``state`` (a :class:`ContactDetectorState`), with ``params`` a
    (1,) :data:`CONTACT_PARAMS` record. Inputs (4,): s_φ, φ, stance and swing durations,
    foot heights (m), normal forces (N). Returns 0, or 1 + the index of an invalid
    argument (nothing is changed then)."""
    bad = _check_inputs(sched_in, phase, t_st, t_sw, height, force)
    if bad:
        return bad
    p = params[0]
    mem = state.initialised
    shat = state.shat
    counter = state.counter
    touched = state.touched
    prev_sched = state.prev_sched
    out = state.fused
    flags = state.flags
    init = mem[0]
    wp = p.prior_weight
    wz = p.height_weight
    wf = p.force_weight
    wsum = wp + wz + wf
    confirm = p.confirm_ticks
    enabled = state.enabled[0]
    for i in range(4):
        s = sched_in[i] != 0
        phi = min(max(phase[i], 0.0), 1.0)
        pr = _prior(s, phi, p.sigma_stance_start, p.sigma_stance_end, p.sigma_swing_start, p.sigma_swing_end)
        zr = height[i] / p.height_sigma
        pz = math.exp(-0.5 * zr * zr)
        pf = 0.5 * (1.0 + math.erf((force[i] - p.force_mean) / (p.force_sigma * _SQRT2)))
        x = (wp * pr + wz * pz + wf * pf) / wsum
        if x < 0.0:
            x = 0.0
        elif x > 1.0:
            x = 1.0
        out[_PRIOR, i] = pr
        out[_PZ, i] = pz
        out[_PF, i] = pf
        if not enabled:  # ablation: the schedule passes through
            out[_X, i] = 1.0 if s else 0.0
            flags[_SHAT, i] = s
            flags[_EARLY, i] = False
            flags[_LATE, i] = False
            continue
        if not init:
            shat[i] = x >= 0.5
            counter[i] = 0
        elif shat[i]:
            if x <= p.contact_off:
                counter[i] += 1
                if counter[i] >= confirm:
                    shat[i] = False
                    counter[i] = 0
            else:
                counter[i] = 0
        else:
            if x >= p.contact_on:
                counter[i] += 1
                if counter[i] >= confirm:
                    shat[i] = True
                    counter[i] = 0
            else:
                counter[i] = 0
        if prev_sched[i] and not s:  # scheduled lift-off: a new contact period follows
            touched[i] = False
        prev_sched[i] = s
        t_seg = phi * (t_st[i] if s else t_sw[i])
        early = shat[i] and (not s) and t_seg >= p.liftoff_blanking
        if shat[i] and (s or early):
            touched[i] = True
        late = s and (not shat[i]) and (not touched[i]) and t_seg + 1e-9 >= p.late_grace
        out[_X, i] = x
        flags[_SHAT, i] = shat[i]
        flags[_EARLY, i] = early
        flags[_LATE, i] = late
    mem[0] = True
    return 0


@njit(cache=True)
def detected_contact(state):
    """(ŝ, early touchdown, late touchdown), (4,) bool views of ``state``'s last update."""
    return state.flags[_SHAT], state.flags[_EARLY], state.flags[_LATE]


_ARG_NAMES = (
    "scheduled_contact",
    "phase",
    "stance_duration",
    "swing_duration",
    "foot_height",
    "normal_force",
)
_ARG_EXPECT = (
    "finite booleans or 0/1",
    "finite values in [0, 1]",
    "finite durations >= 0 s",
    "finite durations >= 0 s",
    "finite numbers (m)",
    "finite numbers (N)",
)


def _fast4(value, what: str) -> np.ndarray:
    """(4,) float64 or bool array for the kernels (no copy when it already is one)."""
    if (
        type(value) is np.ndarray
        and value.shape == (4,)
        and (value.dtype == np.float64 or value.dtype == np.bool_)
    ):
        return value
    try:
        arr = np.asarray(value)
        if arr.dtype != np.bool_:
            arr = arr.astype(np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r}: expected four numbers") from None
    if arr.shape != (4,):
        raise ValueError(f"{what} shape {arr.shape}: expected (4,) (legs FR, FL, HR, HL)")
    return arr


def phase_contact_prior(
    scheduled_contact: np.ndarray, phase: np.ndarray, config: ContactDetectorConfig | None = None
) -> np.ndarray:
    """Gait-phase contact prior π (4,), eq. (10)–(12) form (module docstring, model a)."""
    c = config or ContactDetectorConfig()
    sched = _fast4(scheduled_contact, "scheduled_contact")
    phi = _fast4(phase, "phase").astype(float)
    if not np.all((phi >= 0.0) & (phi <= 1.0)):
        raise ValueError(f"phase = {phase!r}: expected finite values in [0, 1]")
    return np.array(
        [
            _prior(
                bool(sched[i]),
                float(phi[i]),
                c.sigma_stance_start,
                c.sigma_stance_end,
                c.sigma_swing_start,
                c.sigma_swing_end,
            )
            for i in range(4)
        ]
    )


class ContactDetector:
    """Per-leg fusion of gait phase, foot height and foot force (ref. [11]).

    ``update(...)`` once per locomotion tick (1 kHz), before the gait scheduler's step;
    feed ``estimate.contact`` to :meth:`controllers.gait.GaitScheduler.step`.
    """

    def __init__(self, config: ContactDetectorConfig | None = None):
        self.config = config or ContactDetectorConfig()
        if not isinstance(self.config, ContactDetectorConfig):
            raise ValueError(f"config = {config!r}: expected a ContactDetectorConfig")
        self.params = contact_params(self.config)
        """The (1,) :data:`CONTACT_PARAMS` record the compiled step reads."""
        self.state, self.kernel_state = contact_detector_state(self.config.enabled)
        """The :class:`ContactDetectorState` that :func:`contact_step` updates, and the
        arrays it views, as a compiled tick takes them (:func:`contact_views`)."""
        self._probability = self.state.fused[_X]  # the view :meth:`probability` copies

    @property
    def posterior_variance(self) -> float:
        """Variance of x after each update: (1/Σ_φ + 1/Σ_z + 1/Σ_f)⁻¹ (constant)."""
        c = self.config
        return 1.0 / (1.0 / c.prior_variance + 1.0 / c.height_variance + 1.0 / c.force_variance)

    @property
    def enabled(self) -> bool:
        """Fusing now (False: the schedule passes through)."""
        return bool(self.state.enabled[0])

    def set_enabled(self, enabled: bool) -> None:
        """Fuse (True) or pass the schedule through (False, as ``config.enabled=False``)
        from the next update on; switching back on starts afresh (:meth:`reset`). A
        detector built with ``enabled=False`` stays off."""
        want = bool(enabled) and self.config.enabled
        if want == self.enabled:
            return
        self.state.enabled[0] = want
        if want:
            self.reset()

    def reset(self) -> None:
        """Forget ŝ and the hysteresis state; the next update initialises ŝ from x ≥ ½."""
        st = self.state
        st.initialised[0] = False
        st.shat[:] = False
        st.counter[:] = 0
        st.touched[:] = False
        st.prev_sched[:] = False

    def update(
        self,
        scheduled_contact: np.ndarray,
        phase: np.ndarray,
        stance_duration: np.ndarray,
        swing_duration: np.ndarray,
        foot_height: np.ndarray,
        normal_force: np.ndarray,
    ) -> ContactEstimate:
        """Fuse one tick of measurements.

        Args (all (4,), legs FR, FL, HR, HL):
            scheduled_contact: s_φ, bool (``GaitScheduler.scheduled_contact``).
            phase: φ ∈ [0, 1] within the current scheduled segment (``.phase``).
            stance_duration, swing_duration: s, durations of the scheduled segments
                (``.stance_duration``, ``.swing_duration``); with φ they give the time
                since the last scheduled touchdown or lift-off.
            foot_height: m, foot height above the locally estimated ground.
            normal_force: N, estimated normal ground reaction force (positive pushing the
                robot up), e.g. ``estimate_foot_forces(...)[:, 2]`` on flat ground.

        Returns a :class:`ContactEstimate` of fresh arrays.
        """
        args = (scheduled_contact, phase, stance_duration, swing_duration, foot_height, normal_force)
        arrs = [_fast4(a, n) for a, n in zip(args, _ARG_NAMES, strict=True)]
        if arrs[0].dtype != np.bool_ and not np.all(np.isfinite(arrs[0])):
            raise ValueError(f"scheduled_contact = {scheduled_contact!r}: expected finite booleans or 0/1")
        bad = contact_step(self.state, self.params, arrs[0], arrs[1], arrs[2], arrs[3], arrs[4], arrs[5])
        if bad:
            k = bad - 1
            raise ValueError(f"{_ARG_NAMES[k]} = {args[k]!r}: expected {_ARG_EXPECT[k]} (no NaN or inf)")
        return self.estimate()

    def estimate(self) -> ContactEstimate:
        """The last update's :class:`ContactEstimate` (fresh arrays)."""
        o = self.state.fused.copy()
        b = self.state.flags.copy()
        return ContactEstimate(o[_X], b[_SHAT], b[_EARLY], b[_LATE], o[_PRIOR], o[_PZ], o[_PF])

    def probability(self) -> np.ndarray:
        """The last update's fused contact probability x (a fresh (4,) array): the one
        field of :meth:`estimate` the controller hands out every tick."""
        return self._probability.copy()

    def update_trusted(self, scheduler, foot_height: np.ndarray, normal_force: np.ndarray) -> ContactEstimate:
        """:meth:`update_from_scheduler` for the controller's own tick: the scheduler's
        arrays and float64 (4,) heights and forces go straight to the compiled fusion,
        which checks their values (bad ones re-run :meth:`update` for its error)."""
        bad = contact_step(
            self.state,
            self.params,
            scheduler.scheduled_contact,
            scheduler.phase,
            scheduler.stance_duration,
            scheduler.swing_duration,
            foot_height,
            normal_force,
        )
        if bad:
            return self.update_from_scheduler(scheduler, foot_height, normal_force)
        return self.estimate()

    def update_from_scheduler(
        self, scheduler, foot_height: np.ndarray, normal_force: np.ndarray
    ) -> ContactEstimate:
        """:meth:`update` with the prior inputs read from a ``GaitScheduler``."""
        return self.update(
            scheduler.scheduled_contact,
            scheduler.phase,
            scheduler.stance_duration,
            scheduler.swing_duration,
            foot_height,
            normal_force,
        )


# --- force estimate ---------------------------------------------------------------------------


@njit(cache=True)
def foot_forces_kernel(jac, tau, rot, lam2, out):
    """Returns 0, or 1/2/3 when jac/tau/rot holds a non-finite number."""
    for v in jac.ravel():
        if not math.isfinite(v):
            return 1
    for v in tau:
        if not math.isfinite(v):
            return 2
    for v in rot.ravel():
        if not math.isfinite(v):
            return 3
    for i in range(4):
        J = jac[i]
        t0 = tau[3 * i]
        t1 = tau[3 * i + 1]
        t2 = tau[3 * i + 2]
        # b = J τ; A = J Jᵀ + λ² I; F_body = −A⁻¹ b  (= −J⁻ᵀ τ when λ = 0)
        b0 = J[0, 0] * t0 + J[0, 1] * t1 + J[0, 2] * t2
        b1 = J[1, 0] * t0 + J[1, 1] * t1 + J[1, 2] * t2
        b2 = J[2, 0] * t0 + J[2, 1] * t1 + J[2, 2] * t2
        a00 = J[0, 0] * J[0, 0] + J[0, 1] * J[0, 1] + J[0, 2] * J[0, 2] + lam2
        a01 = J[0, 0] * J[1, 0] + J[0, 1] * J[1, 1] + J[0, 2] * J[1, 2]
        a02 = J[0, 0] * J[2, 0] + J[0, 1] * J[2, 1] + J[0, 2] * J[2, 2]
        a11 = J[1, 0] * J[1, 0] + J[1, 1] * J[1, 1] + J[1, 2] * J[1, 2] + lam2
        a12 = J[1, 0] * J[2, 0] + J[1, 1] * J[2, 1] + J[1, 2] * J[2, 2]
        a22 = J[2, 0] * J[2, 0] + J[2, 1] * J[2, 1] + J[2, 2] * J[2, 2] + lam2
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        det = a00 * c00 + a01 * c01 + a02 * c02
        if not (det > 1e-300):
            for r in range(3):
                out[i, r] = 0.0
            continue
        f0 = -(c00 * b0 + c01 * b1 + c02 * b2) / det
        f1 = -(c01 * b0 + c11 * b1 + c12 * b2) / det
        f2 = -(c02 * b0 + c12 * b1 + c22 * b2) / det
        for r in range(3):
            out[i, r] = rot[r, 0] * f0 + rot[r, 1] * f1 + rot[r, 2] * f2
    return 0


def _fast(value, shape):
    """C-contiguous float64 array of ``shape`` (no copy when it already is one), or None."""
    if not (type(value) is np.ndarray and value.dtype == np.float64 and value.flags.c_contiguous):
        try:
            value = np.ascontiguousarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            return None
    return value if value.shape == shape else None


def estimate_foot_forces(
    jacobians: np.ndarray,
    torques: np.ndarray,
    R_body: np.ndarray,
    bias_torques: np.ndarray | None = None,
    damping: float = 0.01,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Ground reaction forces (4, 3), world frame, N, from joint torques (ref. [11] force
    model input).

    With the legs' own dynamics neglected (light legs, Sec. III-B) or removed through
    ``bias_torques`` (e.g. gravity and Coriolis torques of the leg model), static balance
    of each leg gives ``τ_i + J_iᵀ F_i = 0``, so ``F_i = −J_i⁻ᵀ τ_i`` in the body frame,
    and ``R_body F_i`` in the world frame. The inverse is guarded near singular legs
    (straight knee) by damped least squares: ``F_i = −(J_i J_iᵀ + λ² I)⁻¹ J_i τ_i``, with
    ``λ = damping`` m (0.01 m: 0.2 % bias at a nominal stance, where J's singular values
    are ≳ 0.2 m; bounded forces at a singularity). A leg whose system is degenerate gets
    zero force.

    Args:
        jacobians: (4, 3, 3) foot Jacobians ∂p_foot/∂q_i in the body frame (as
            ``LegKinematics.forward``), legs FR, FL, HR, HL.
        torques: (12,) joint torques applied by the actuators, N·m.
        R_body: (3, 3) body-to-world rotation.
        bias_torques: optional (12,) torques not due to contact, subtracted first.
        damping: λ, m, ≥ 0.
        out: optional (4, 3) float64 array to write into.
    """
    J = _fast(jacobians, (4, 3, 3))
    tau = _fast(torques, (12,))
    R = _fast(R_body, (3, 3))
    if bias_torques is not None:
        b = _fast(bias_torques, (12,))
        if b is None:
            raise ValueError(f"bias_torques = {bias_torques!r}: expected finite (12,) torques")
        if tau is not None:
            tau = tau - b
    try:
        damping = float(damping)
    except (TypeError, ValueError):
        damping = math.nan
    if not (math.isfinite(damping) and damping >= 0.0):
        raise ValueError(f"damping = {damping!r}: expected a finite number >= 0 m")
    if out is None:
        out = np.empty((4, 3))
    elif (
        type(out) is not np.ndarray
        or out.shape != (4, 3)
        or out.dtype != np.float64
        or not out.flags.c_contiguous
    ):
        raise ValueError("out: expected a C-contiguous (4, 3) float64 array")
    bad = (
        1
        if J is None
        else 2
        if tau is None
        else 3
        if R is None
        else foot_forces_kernel(J, tau, R, damping * damping, out)
    )
    if bad:
        what = ("jacobians", "torques", "R_body")[bad - 1]
        value = (jacobians, torques if bias_torques is None else (torques, bias_torques), R_body)[bad - 1]
        expected = (
            "a finite (4, 3, 3) array (legs FR, FL, HR, HL, body frame)",
            "finite (12,) joint torques, N·m (and bias_torques)",
            "a finite (3, 3) rotation matrix",
        )[bad - 1]
        raise ValueError(f"{what} = {value!r}: expected {expected}")
    return out
