"""Virtual predictive support polygon, paper Sec. III-F, eq. (10)–(15).

Each foot gets a phase-dependent weight. With φ ∈ [0, 1] the phase within the foot's current
scheduled contact (stance) or swing phase:

    K_c(φ) = ½ [ erf(φ / (σ_c0 √2)) + erf((1 − φ) / (σ_c1 √2)) ]            (10)
    K_c̄(φ) = ½ [ 2 + erf(−φ / (σ_s0 √2)) + erf((φ − 1) / (σ_s1 √2)) ]       (11)
    Φ = s_φ K_c(φ) + (1 − s_φ) K_c̄(φ)                                       (12)

``K_c`` is ≈ 0.5 at touchdown, ≈ 1 in mid-stance and ≈ 0.5 at liftoff; ``K_c̄`` is ≈ 0.5 at
liftoff, ≈ 0 in mid-swing and ≈ 0.5 at touchdown, so Φ is continuous through the contact
switches (to within ½ erfc(1 / (σ √2)), 1e-11 for σ = 0.15).

Virtual points between each foot and its neighbours around the body, seen from above
(counterclockwise order FR → FL → HL → HR; ``−`` is the clockwise neighbour, ``+`` the
counterclockwise one):

    ξ_i^− = Φ_i p_i + (1 − Φ_i) p_{i−},   ξ_i^+ = Φ_i p_i + (1 − Φ_i) p_{i+}    (13)
    ξ_i = (Φ_i p_i + Φ_{i−} ξ_i^− + Φ_{i+} ξ_i^+) / (Φ_i + Φ_{i−} + Φ_{i+})     (14)
    p_CoM,d = (1/4) Σ_i ξ_i                                                   (15)

Choice of σ (the paper gives none): all four σ = 0.15 (our choice). The weights are sums of
Gaussian error functions, so a boundary's influence reaches about 2σ into the phase: at a
distance σ from a boundary K_c = ½(1 + erf(1/√2)) ≈ 0.84, at 2σ ≈ 0.977, and at mid-phase
(3.3σ from both ends) K_c = 0.9991 and K_c̄ = 0.0009 (≈ 1 mid-stance, ≈ 0 mid-swing, as the
paper intends), while at φ = 0 and φ = 1 both are 0.5 to 1e-11 (the continuity at
touchdown/liftoff). Smaller σ (0.05) would hold the CoM target on the support line until
the last few percent of each phase and then move it abruptly; larger σ (≥ 0.25) would no
longer reach 1 and 0 mid-phase (K_c(0.5) = 0.95 at σ = 0.25), blurring the stance/swing
distinction. For a 0.25 s trot stance, σ = 0.15 spreads the shift over roughly ±40–75 ms
around each switch: slow against the 1 kHz loop, and about the 0.14 s time constant of the
CoM PD loop (ω_n ≈ 7 rad/s), so the target is smooth but still followed.

Inside eq. (14) each Φ is floored at ``weight_floor`` (1e-9), so the vertex stays defined
(the mean of the foot and its two neighbours) even when all three weights vanish, e.g. in a
flight phase; this changes Φ by at most 1e-9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "SupportPolygonConfig",
    "SupportPolygon",
    "support_weights",
    "predictive_support_polygon",
    "CCW_NEXT",
    "CW_NEXT",
]

#: Counterclockwise (+) neighbour of each leg FR, FL, HR, HL (order FR → FL → HL → HR).
CCW_NEXT = np.array([1, 3, 0, 2])
#: Clockwise (−) neighbour of each leg FR, FL, HR, HL.
CW_NEXT = np.array([2, 0, 3, 1])

_SQRT2 = math.sqrt(2.0)
_CW = tuple(int(v) for v in CW_NEXT)
_CCW = tuple(int(v) for v in CCW_NEXT)
_PHASE_TOL = 1e-9


@dataclass(frozen=True)
class SupportPolygonConfig:
    """Widths of the error-function ramps of eq. (10)–(11), in units of normalised phase.

    Defaults 0.15 are our choice (the paper gives no values); see the module docstring.
    """

    sigma_c0: float = 0.15
    """Stance, ramp after touchdown (eq. 10)."""
    sigma_c1: float = 0.15
    """Stance, ramp before liftoff (eq. 10)."""
    sigma_s0: float = 0.15
    """Swing, ramp after liftoff (eq. 11)."""
    sigma_s1: float = 0.15
    """Swing, ramp before touchdown (eq. 11)."""
    weight_floor: float = 1e-9
    """Lower bound applied to Φ inside eq. (14) (our choice, keeps the vertex defined)."""

    def __post_init__(self) -> None:
        for name in ("sigma_c0", "sigma_c1", "sigma_s0", "sigma_s1"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float, np.floating, np.integer))
                or not math.isfinite(v)
                or v <= 0
            ):
                raise ValueError(f"SupportPolygonConfig.{name} = {v!r}: expected a finite number > 0")
        v = self.weight_floor
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not 0 < v < 1e-3:
            raise ValueError(f"SupportPolygonConfig.weight_floor = {v!r}: expected a number in (0, 1e-3)")


def _check_phase_contact(phase, scheduled_contact) -> tuple[list, list]:
    """Validated phases (clipped to [0, 1]) and contacts, as Python lists of 4."""
    try:
        ph = np.asarray(phase, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"phase = {phase!r}: expected 4 numbers in [0, 1]") from exc
    if ph.shape != (4,):
        raise ValueError(f"phase has shape {ph.shape}: expected (4,) (legs FR, FL, HR, HL)")
    ph_list = ph.tolist()
    for v in ph_list:  # NaN fails the range test too
        if not (-_PHASE_TOL <= v <= 1.0 + _PHASE_TOL):
            raise ValueError(f"phase = {ph!r}: expected finite values in [0, 1]")
    ph_list = [min(max(v, 0.0), 1.0) for v in ph_list]
    sc = np.asarray(scheduled_contact)
    if sc.shape != (4,):
        raise ValueError(f"scheduled_contact has shape {sc.shape}: expected (4,) booleans")
    sc_list = sc.tolist()
    if sc.dtype != np.bool_:
        if sc.dtype.kind not in "iuf" or any(v not in (0, 1) for v in sc_list):
            raise ValueError(f"scheduled_contact = {scheduled_contact!r}: expected 4 booleans or 0/1 values")
        sc_list = [bool(v) for v in sc_list]
    return ph_list, sc_list


def support_weights(
    phase, scheduled_contact, config: SupportPolygonConfig = SupportPolygonConfig()
) -> np.ndarray:
    """Weights Φ (4,) of paper eq. (10)–(12), legs FR, FL, HR, HL.

    Args:
        phase: (4,) phase φ ∈ [0, 1] of each leg within its current stance or swing phase.
        scheduled_contact: (4,) scheduled contact s_φ (True = stance, False = swing).
        config: the ramp widths σ.
    """
    if not isinstance(config, SupportPolygonConfig):
        raise ValueError(f"config = {config!r}: expected a SupportPolygonConfig")
    ph, sc = _check_phase_contact(phase, scheduled_contact)
    return np.array(_weights(ph, sc, config))


def _weights(ph: list, sc: list, c: SupportPolygonConfig) -> list:
    out = [0.0] * 4
    erf = math.erf
    kc0, kc1 = 1.0 / (c.sigma_c0 * _SQRT2), 1.0 / (c.sigma_c1 * _SQRT2)
    ks0, ks1 = 1.0 / (c.sigma_s0 * _SQRT2), 1.0 / (c.sigma_s1 * _SQRT2)
    for i in range(4):
        p = ph[i]
        if sc[i]:
            out[i] = 0.5 * (erf(p * kc0) + erf((1.0 - p) * kc1))  # eq. (10)
        else:
            out[i] = 0.5 * (2.0 + erf(-p * ks0) + erf((p - 1.0) * ks1))  # eq. (11)
    return out  # eq. (12)


@njit(cache=True)
def _polygon_kernel(xy, ph, sc, kc0, kc1, ks0, ks1, floor, cw, ccw, com_out, verts_out):
    """Eq. (10)–(15) for checked inputs: phases ``ph`` (4,) clipped to [0, 1], contacts
    ``sc`` (4,) bool, foot ground projections ``xy`` (4, ≥ 2); writes p_CoM,d (2,) and the
    vertices ξ_i (4, 2). The same operations in the same order as the checked Python form
    had (so the result is the same to the bit)."""
    w = np.empty(4)
    for i in range(4):
        p = min(max(ph[i], 0.0), 1.0)
        if sc[i]:
            v = 0.5 * (math.erf(p * kc0) + math.erf((1.0 - p) * kc1))  # eq. (10)
        else:
            v = 0.5 * (2.0 + math.erf(-p * ks0) + math.erf((p - 1.0) * ks1))  # eq. (11)
        w[i] = max(v, floor)  # eq. (12), floored inside eq. (14)
    sx = 0.0
    sy = 0.0
    for i in range(4):
        m, n = cw[i], ccw[i]
        wi, wm, wp = w[i], w[m], w[n]
        den = wi + wm + wp
        for k in range(2):
            pi = xy[i, k]
            xi_minus = wi * pi + (1.0 - wi) * xy[m, k]  # eq. (13)
            xi_plus = wi * pi + (1.0 - wi) * xy[n, k]
            verts_out[i, k] = (wi * pi + wm * xi_minus + wp * xi_plus) / den  # eq. (14)
        sx += verts_out[i, 0]
        sy += verts_out[i, 1]
    com_out[0] = sx / 4.0  # eq. (15)
    com_out[1] = sy / 4.0


class SupportPolygon:
    """:func:`predictive_support_polygon` for the controller's own 1 kHz tick: one
    compiled call on arrays it owns (foot positions float64 (4, 3), the scheduler's phase
    and contact arrays), writing into preallocated outputs."""

    def __init__(self, config: SupportPolygonConfig = SupportPolygonConfig()):
        if not isinstance(config, SupportPolygonConfig):
            raise ValueError(f"config = {config!r}: expected a SupportPolygonConfig")
        c = config
        self._k = (
            1.0 / (c.sigma_c0 * _SQRT2),
            1.0 / (c.sigma_c1 * _SQRT2),
            1.0 / (c.sigma_s0 * _SQRT2),
            1.0 / (c.sigma_s1 * _SQRT2),
            c.weight_floor,
        )
        # The ramp constants (kc0, kc1, ks0, ks1, floor), p_CoM,d (2,) and the vertices (4, 2)
        # in one flat array (the layout ``polygon_tick`` reads), the neighbours (cw, ccw) in
        # another: ``kernel_args``, what a compiled caller passes on (two arrays cross).
        flat = np.zeros(15)
        flat[0:5] = self._k
        self._cw = CW_NEXT.astype(np.int64)
        self._ccw = CCW_NEXT.astype(np.int64)
        self.com_xy = flat[5:7]
        self.vertices = flat[7:15].reshape(4, 2)
        self.kernel_args = (flat, np.concatenate([self._cw, self._ccw]))
        """(constants, p_CoM,d and vertices; the cw and ccw neighbours): the plain tuple a
        compiled caller passes to :func:`polygon_tick` (the balance QP's tick,
        ``controllers.balance_qp._balance_tick_kernel``), writing this polygon's outputs."""

    def update(self, foot_world: np.ndarray, phase: np.ndarray, scheduled_contact: np.ndarray) -> np.ndarray:
        """p_CoM,d (2,) of eq. (15) (the array is reused: copy it to keep it)."""
        kc0, kc1, ks0, ks1, floor = self._k
        _polygon_kernel(
            foot_world,
            phase,
            scheduled_contact,
            kc0,
            kc1,
            ks0,
            ks1,
            floor,
            self._cw,
            self._ccw,
            self.com_xy,
            self.vertices,
        )
        return self.com_xy


@njit(cache=True)
def polygon_tick(foot_world, phase, scheduled_contact, kernel_args):
    """:meth:`SupportPolygon.update` inside a compiled caller, on the polygon's
    ``kernel_args``: eq. (10)-(15) into its ``com_xy`` and ``vertices``; returns ``com_xy``."""
    flat, neighbours = kernel_args
    com_xy = flat[5:7]
    _polygon_kernel(
        foot_world,
        phase,
        scheduled_contact,
        flat[0],
        flat[1],
        flat[2],
        flat[3],
        flat[4],
        neighbours[0:4],
        neighbours[4:8],
        com_xy,
        flat[7:15].reshape(4, 2),
    )
    return com_xy


def predictive_support_polygon(
    foot_xy, phase, scheduled_contact, config: SupportPolygonConfig = SupportPolygonConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Desired CoM position and polygon vertices, paper eq. (13)–(15).

    Args:
        foot_xy: (4, 2) ground projections of the feet FR, FL, HR, HL (world frame, m; for
            feet in swing, e.g. the planned touchdown or the current position, as the caller
            chooses). A (4, 3) array is accepted and its z column ignored.
        phase, scheduled_contact, config: as in ``support_weights``.

    Returns:
        ``(com_xy, vertices)``: the desired CoM ground position (2,) of eq. (15) and the
        vertices ξ_i (4, 2) of eq. (14), legs FR, FL, HR, HL.
    """
    if not isinstance(config, SupportPolygonConfig):
        raise ValueError(f"config = {config!r}: expected a SupportPolygonConfig")
    try:
        p = np.asarray(foot_xy, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"foot_xy = {foot_xy!r}: expected a (4, 2) array of numbers") from exc
    if p.shape not in ((4, 2), (4, 3)):
        raise ValueError(f"foot_xy has shape {p.shape}: expected (4, 2) (or (4, 3), z ignored)")
    p = p[:, :2]
    if not np.isfinite(p).all():
        raise ValueError(f"foot_xy = {p!r}: expected finite values (no NaN or inf)")
    ph, sc = _check_phase_contact(phase, scheduled_contact)
    floor = config.weight_floor
    w = [max(v, floor) for v in _weights(ph, sc, config)]
    xy = p.tolist()
    verts = []
    for i in range(4):
        m, n = _CW[i], _CCW[i]
        wi, wm, wp = w[i], w[m], w[n]
        den = wi + wm + wp
        vertex = []
        for k in range(2):
            pi = xy[i][k]
            xi_minus = wi * pi + (1.0 - wi) * xy[m][k]  # eq. (13)
            xi_plus = wi * pi + (1.0 - wi) * xy[n][k]
            vertex.append((wi * pi + wm * xi_minus + wp * xi_plus) / den)  # eq. (14)
        verts.append(vertex)
    com_xy = np.array([sum(v[0] for v in verts) / 4.0, sum(v[1] for v in verts) / 4.0])  # eq. (15)
    return com_xy, np.array(verts)
