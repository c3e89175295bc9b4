"""Posture adjustment on sloped terrain, paper Sec. III-G, eq. (16)–(18).

The walking surface is modelled as the plane

    z(x, y) = a_0 + a_1 x + a_2 y                                   (16)

fitted to the most recent contact point of each leg by least squares,

    a = (Wᵀ W)† Wᵀ p_z,   W = [1  p_x  p_y]  (4 × 3)                (17), (18)

with † the Moore–Penrose pseudoinverse. ``fit_ground_plane`` solves the same problem after
subtracting the mean x and y of the footholds (and maps the result back): this leaves the
answer unchanged whenever the footholds span a plane (W of full rank, the unique
least-squares solution) and keeps the normal matrix well conditioned far from the world
origin (at x ≈ 100 m the uncentred WᵀW has a condition number near 1e10). When the footholds
do not span a plane (collinear or coincident), the pseudoinverse in centred coordinates
gives the minimum-norm slope: no tilt across the missing direction, a horizontal plane for
coincident points. Directions along which the footholds spread less than ``min_spread``
(RMS, 1 mm by default) count as missing, so near-duplicate footholds cannot yield huge
slopes from millimetre noise.

Sign convention of ``plane_posture``: ZYX Euler angles, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
(body → world). Positive roll lifts the left side (rotation about +x); positive pitch
lowers the nose (rotation about +y). The returned roll and pitch make the body z axis equal
to the plane's upward normal ``n ∝ (−a_1, −a_2, 1)`` for the given heading, so the trunk is
parallel to the plane: on a plane rising along the heading, ``pitch = −atan(slope)`` (nose
up); on a plane rising to the robot's right, ``roll < 0``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["fit_ground_plane", "plane_posture", "plane_height", "plane_normal"]


def _as_coeffs(a) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"a = {a!r}: expected 3 plane coefficients (a0, a1, a2)") from exc
    if arr.shape != (3,):
        raise ValueError(f"a has shape {arr.shape}: expected (3,) plane coefficients (a0, a1, a2)")
    if not np.isfinite(arr).all():
        raise ValueError(f"a = {arr!r}: expected finite values (no NaN or inf)")
    return arr


def fit_ground_plane(footholds, min_spread: float = 1e-3) -> np.ndarray:
    """Plane coefficients ``a = (a_0, a_1, a_2)`` of eq. (16) fitted to ``footholds``, eq. (17)–(18).

    Args:
        footholds: (N, 3) contact points in the world frame, m (N = 4 in the paper: the most
            recent contact of each leg FR, FL, HR, HL; any N ≥ 1 works).
        min_spread: RMS spread (m) below which a horizontal direction counts as degenerate.

    Returns:
        (3,) coefficients; ``z = a_0 + a_1 x + a_2 y``. Never NaN for finite input.
    """
    try:
        p = np.asarray(footholds, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"footholds = {footholds!r}: expected an (N, 3) array of numbers") from exc
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"footholds has shape {p.shape}: expected (N, 3) with N >= 1, e.g. (4, 3)")
    if not np.isfinite(p).all():
        raise ValueError(f"footholds = {p!r}: expected finite values (no NaN or inf)")
    if not (
        isinstance(min_spread, (int, float, np.floating)) and math.isfinite(min_spread) and min_spread >= 0
    ):
        raise ValueError(f"min_spread = {min_spread!r}: expected a finite number >= 0")
    out = np.empty(3)
    _fit_plane_kernel(np.ascontiguousarray(p), float(min_spread), out)
    return out


def fit_ground_plane_trusted(footholds: np.ndarray) -> np.ndarray:
    """:func:`fit_ground_plane` (default ``min_spread``) of a C-contiguous float64 (N, 3)
    array, for the controller's own tick: a non-finite result (from non-finite footholds)
    goes through the checked function, which names them."""
    out = np.empty(3)
    _fit_plane_kernel(footholds, 1e-3, out)
    if not math.isfinite(out[0] + out[1] + out[2]):
        return fit_ground_plane(footholds)
    return out


@njit(cache=True)
def _fit_plane_kernel(p, min_spread, out):
    """Least squares of eq. (17)–(18) through centred normal equations: WcᵀWc = diag(N, M)
    with M the 2×2 scatter of (x, y) (the centred columns are orthogonal to the column of
    ones); the slope is M† rhs with M's eigenvalues at or below ``N min_spread²`` (and
    1e-12 of the largest) dropped, M's eigen-decomposition in closed form."""
    n = p.shape[0]
    mx = my = mz = 0.0
    for i in range(n):
        mx += p[i, 0]
        my += p[i, 1]
        mz += p[i, 2]
    mx /= n
    my /= n
    mz /= n
    a = b = c = rx = ry = 0.0
    for i in range(n):
        dx = p[i, 0] - mx
        dy = p[i, 1] - my
        dz = p[i, 2] - mz
        a += dx * dx
        b += dx * dy
        c += dy * dy
        rx += dx * dz
        ry += dy * dz
    half = 0.5 * (a - c)
    disc = math.sqrt(half * half + b * b)
    mid = 0.5 * (a + c)
    lam_big = mid + disc
    lam_small = mid - disc
    theta = 0.5 * math.atan2(2.0 * b, a - c)
    ux, uy = math.cos(theta), math.sin(theta)  # eigenvector of lam_big
    vx, vy = -uy, ux  # eigenvector of lam_small
    cutoff = max(n * min_spread * min_spread, 1e-12 * max(lam_big, 0.0), 1e-300)
    s1 = s2 = 0.0
    if lam_big > cutoff:
        k = (ux * rx + uy * ry) / lam_big
        s1 += k * ux
        s2 += k * uy
    if lam_small > cutoff:
        k = (vx * rx + vy * ry) / lam_small
        s1 += k * vx
        s2 += k * vy
    out[0] = mz - s1 * mx - s2 * my
    out[1] = s1
    out[2] = s2


def plane_height(a, x, y):
    """Height ``z = a_0 + a_1 x + a_2 y`` of the plane, eq. (16); ``x``, ``y`` broadcast."""
    a = _as_coeffs(a)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    z = a[0] + a[1] * x + a[2] * y
    return float(z) if np.ndim(z) == 0 else z


def plane_normal(a) -> np.ndarray:
    """Unit upward normal (3,) of the plane ``z = a_0 + a_1 x + a_2 y``: ∝ (−a_1, −a_2, 1)."""
    a = _as_coeffs(a)
    return _unit_normal(a[1], a[2])


def _unit_normal(a1, a2) -> np.ndarray:
    n = np.array([-a1, -a2, 1.0])
    return n / np.linalg.norm(n)


def plane_posture(a, yaw: float) -> tuple[float, float]:
    """Body ``(roll_des, pitch_des)`` (rad) that align the trunk with the plane ``a`` at ``yaw``.

    ZYX Euler convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``; positive pitch is nose-down,
    positive roll lifts the left side. With ``n' = Rz(−yaw) n`` the normal in the heading
    frame, ``R e_z = n`` gives ``pitch = atan2(n'_x, n'_z)`` and
    ``roll = atan2(−n'_y, √(n'_x² + n'_z²))``. At yaw 0 on a plane rising 0.3 per m in x:
    pitch = −atan(0.3) (nose up), roll = 0; at yaw 90° the same plane gives a roll of
    −atan(0.3) (right side up) and no pitch.
    """
    a = _as_coeffs(a)
    try:
        psi = float(yaw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"yaw = {yaw!r}: expected a finite angle in rad") from exc
    if not math.isfinite(psi):
        raise ValueError(f"yaw = {yaw!r}: expected a finite angle in rad")
    return plane_posture_trusted(a[1], a[2], psi)


def plane_posture_trusted(a1: float, a2: float, yaw: float) -> tuple[float, float]:
    """:func:`plane_posture` of the plane's slopes ``a1``, ``a2`` for the controller's own
    tick, whose plane and yaw are finite floats by construction: no checks. The unit
    normal's arithmetic is ``_unit_normal``'s, step by step (the sum of squares by the
    same ``dot`` as ``np.linalg.norm``, its correctly rounded square root, one division
    per component) without its array calls: the same bits, a tenth of the time."""
    v = np.array([-a1, -a2, 1.0])
    norm = math.sqrt(v.dot(v))
    n0, n1, nz = -a1 / norm, -a2 / norm, 1.0 / norm
    c, s = math.cos(yaw), math.sin(yaw)
    nx = c * n0 + s * n1
    ny = -s * n0 + c * n1
    pitch = math.atan2(nx, nz)
    roll = math.atan2(-ny, math.hypot(nx, nz))
    return roll, pitch
