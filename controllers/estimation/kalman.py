"""Stage 2 of the estimator: the linear Kalman filter of eq. (21)–(23) (its typed state
and compiled step)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.estimation.checks import _as_array, _first_bad, _raise_bad
from cheetah3_gym.controllers.estimation.records import EstimatorConfig, estimator_params
from cheetah3_gym.controllers.linalg import cholesky_lower
from cheetah3_gym.plant.params import Cheetah3Params

# ----------------------------------------------------------------------------------------
# Stage 2: linear Kalman filter, eq. (21)–(23)
# ----------------------------------------------------------------------------------------

_NX = 18
_NZ = 28


def _measurement_structure() -> tuple[np.ndarray, np.ndarray]:
    """Rows of the measurement model h(x) = x[ia] − x[ib] (ib = −1: no second term).

    Rows 0–11: foot i position relative to the body, p_i − p_b (3 per foot).
    Rows 12–23: body velocity v_b (3 per foot: −v_b = foot velocity relative to body).
    Rows 24–27: foot height p_i,z.
    """
    ia = np.empty(_NZ, dtype=np.int64)
    ib = np.full(_NZ, -1, dtype=np.int64)
    for i in range(4):
        for k in range(3):
            ia[3 * i + k] = 6 + 3 * i + k
            ib[3 * i + k] = k
            ia[12 + 3 * i + k] = 3 + k
        ia[24 + i] = 6 + 3 * i + 2
    return ia, ib


class KalmanState(NamedTuple):
    """Stage 2's state and work arrays (preallocated), updated in place by
    :func:`estimator_step`."""

    x: np.ndarray
    """(18,) body position, body velocity, foot positions FR, FL, HR, HL (world frame)."""
    P: np.ndarray
    """(18, 18) covariance."""
    u: np.ndarray
    """(3,) the input R a_b + a_g of the last tick (eq. 22)."""
    ia: np.ndarray
    """(28,) int64: h(x) = x[ia] − x[ib] per measurement row (constant)."""
    ib: np.ndarray
    """(28,) int64 (−1: no second term; constant)."""
    xp: np.ndarray
    """(18,) work: the predicted, then updated state."""
    Pp: np.ndarray
    """(18, 18) work: the predicted, then updated covariance."""
    rows: np.ndarray
    """(28,) int64 work: the measurement rows used this tick."""
    z: np.ndarray
    """(28,) work: the measurements."""
    r: np.ndarray
    """(28,) work: their noise variances."""
    CP: np.ndarray
    """(28, 18) work: C P⁻, then L⁻¹ C P⁻."""
    S: np.ndarray
    """(28, 28) work: the innovation covariance, then its Cholesky factor."""
    e: np.ndarray
    """(28,) work: the innovation, then L⁻¹ e."""


_FLOAT_FIELDS = (
    ("x", (_NX,)),
    ("P", (_NX, _NX)),
    ("u", (3,)),
    ("xp", (_NX,)),
    ("Pp", (_NX, _NX)),
    ("z", (_NZ,)),
    ("r", (_NZ,)),
    ("CP", (_NZ, _NX)),
    ("S", (_NZ, _NZ)),
    ("e", (_NZ,)),
)
_INT_FIELDS = (("ia", (_NZ,)), ("ib", (_NZ,)), ("rows", (_NZ,)))
KALMAN_LAYOUT = (_FLOAT_FIELDS, _INT_FIELDS)
"""How a :class:`LinearKalmanFilter` keeps its :class:`KalmanState`: the float64 fields
in one flat array and the int64 ones in another (row-major, in these orders), so that
the state crosses into a compiled tick as two arrays (:func:`kalman_views`)."""


def _flat_views(flat: np.ndarray, fields) -> dict[str, np.ndarray]:
    """{name: view of ``flat``} for consecutive row-major ``fields`` (name, shape)."""
    views, at = {}, 0
    for name, shape in fields:
        n = int(np.prod(shape))
        views[name] = flat[at : at + n].reshape(shape)
        at += n
    return views


@njit(cache=True)
def kalman_views(raw):
    """The :class:`KalmanState` of a :class:`LinearKalmanFilter`'s ``kernel_state`` (its
    flat float64 and int64 arrays, :data:`KALMAN_LAYOUT`), as views."""
    f, i = raw
    return KalmanState(
        f[0:18],
        f[18:342].reshape(18, 18),
        f[342:345],
        i[0:28],
        i[28:56],
        f[345:363],
        f[363:687].reshape(18, 18),
        i[56:84],
        f[687:715],
        f[715:743],
        f[743:1247].reshape(28, 18),
        f[1247:2031].reshape(28, 28),
        f[2031:2059],
    )


@njit(cache=True)
def _kf_step(kf, prm, rot, omega, p_rel, v_rel, trust, htrust, height):
    """One predict + update tick of the linear KF (eq. 21–23 and the residuals e_p, e_v, e_h)
    on ``kf`` (a :class:`KalmanState` whose ``u`` holds this tick's input), with ``prm`` a
    (1,) :data:`ESTIMATOR_PARAMS` record.

    Writes the new state into ``x`` and ``P`` only on success. Returns
    0 on success, 1 if the prediction is not finite, 2 if S is not positive definite,
    3 if the updated state or covariance is not finite or P lost a positive diagonal.
    Returns the number of measurement rows used as well (second value).
    """
    x, P, u, ia, ib = kf.x, kf.P, kf.u, kf.ia, kf.ib
    xp, Pp, act, z, r, CP, S, e = kf.xp, kf.Pp, kf.rows, kf.z, kf.r, kf.CP, kf.S, kf.e
    p = prm[0]
    dt = p.dt
    qp, qv, qf = p.q_position, p.q_velocity, p.q_foot
    rp, rv, rh = p.r_position, p.r_velocity, p.r_height
    kproc, kpos, kvel, kh = p.k_process, p.k_position, p.k_velocity, p.k_height
    n = 18
    # ---- predict: x⁻ = A x + B u, P⁻ = A P Aᵀ + Q (A = I + dt E, E: v → p) -------------
    for k in range(3):
        xp[k] = x[k] + dt * x[3 + k] + 0.5 * dt * dt * u[k]
        xp[3 + k] = x[3 + k] + dt * u[k]
    for j in range(6, n):
        xp[j] = x[j]
    for i in range(n):
        for j in range(n):
            Pp[i, j] = P[i, j]
    for k in range(3):  # rows: (A P)
        for j in range(n):
            Pp[k, j] += dt * P[3 + k, j]
    for k in range(3):  # columns: (A P) Aᵀ
        for i in range(n):
            Pp[i, k] += dt * Pp[i, 3 + k]
    for k in range(3):
        Pp[k, k] += qp
        Pp[3 + k, 3 + k] += qv
    for i in range(4):
        f = qf * (1.0 + (1.0 - trust[i]) * kproc)
        for k in range(3):
            Pp[6 + 3 * i + k, 6 + 3 * i + k] += f
    for j in range(n):
        if not math.isfinite(xp[j]):
            return 1, 0
    # ---- measurements ------------------------------------------------------------------
    m = 0
    for i in range(4):
        px, py, pz = p_rel[i, 0], p_rel[i, 1], p_rel[i, 2]
        # body-frame relative foot velocity ω × p_rel + ṗ_rel
        vx = omega[1] * pz - omega[2] * py + v_rel[i, 0]
        vy = omega[2] * px - omega[0] * pz + v_rel[i, 1]
        vz = omega[0] * py - omega[1] * px + v_rel[i, 2]
        fp = rp * (1.0 + (1.0 - trust[i]) * kpos)
        for k in range(3):
            act[m] = 3 * i + k
            z[m] = rot[k, 0] * px + rot[k, 1] * py + rot[k, 2] * pz
            r[m] = fp
            m += 1
        if trust[i] > 0.0:
            fv = rv * (1.0 + (1.0 - trust[i]) * kvel)
            for k in range(3):
                act[m] = 12 + 3 * i + k
                z[m] = -(rot[k, 0] * vx + rot[k, 1] * vy + rot[k, 2] * vz)
                r[m] = fv
                m += 1
        if htrust[i] > 0.0:
            act[m] = 24 + i
            z[m] = height[i]
            r[m] = rh * (1.0 + (1.0 - htrust[i]) * kh)
            m += 1
    # ---- C P⁻ (m × n), S = C P⁻ Cᵀ + R, innovation e = z − C x⁻ ---------------------------
    for a in range(m):
        ra = act[a]
        i0 = ia[ra]
        i1 = ib[ra]
        if i1 >= 0:
            for j in range(n):
                CP[a, j] = Pp[i0, j] - Pp[i1, j]
            e[a] = z[a] - (xp[i0] - xp[i1])
        else:
            for j in range(n):
                CP[a, j] = Pp[i0, j]
            e[a] = z[a] - xp[i0]
    for a in range(m):
        for b in range(a + 1):
            rb = act[b]
            j0 = ia[rb]
            j1 = ib[rb]
            s = CP[a, j0]
            if j1 >= 0:
                s -= CP[a, j1]
            S[a, b] = s
        S[a, a] += r[a]
    # ---- Cholesky S = L Lᵀ (lower triangle, in place) -------------------------------------
    if not cholesky_lower(S, S, m):
        return 2, m
    # ---- W = L⁻¹ C P⁻ (in place in CP), e ← L⁻¹ e ------------------------------------------
    for a in range(m):
        inv = 1.0 / S[a, a]
        for b in range(a):
            l_ab = S[a, b]
            for j in range(n):
                CP[a, j] -= l_ab * CP[b, j]
            e[a] -= l_ab * e[b]
        for j in range(n):
            CP[a, j] *= inv
        e[a] *= inv
    # ---- x⁺ = x⁻ + Wᵀ e, P⁺ = P⁻ − Wᵀ W (symmetric by construction) ------------------------
    for j in range(n):
        s = xp[j]
        for a in range(m):
            s += CP[a, j] * e[a]
        xp[j] = s
    for i in range(n):
        for j in range(i, n):
            s = Pp[i, j]
            for a in range(m):
                s -= CP[a, i] * CP[a, j]
            Pp[i, j] = s
            Pp[j, i] = s
    for i in range(n):
        if not math.isfinite(xp[i]) or not Pp[i, i] > 0.0 or not math.isfinite(Pp[i, i]):
            return 3, m
        for j in range(n):
            if not math.isfinite(Pp[i, j]):
                return 3, m
    for i in range(n):
        x[i] = xp[i]
        for j in range(n):
            P[i, j] = Pp[i, j]
    return 0, m


_KF_FAILURES = {
    1: "prediction not finite",
    2: "innovation covariance not positive definite",
    3: "updated state or covariance not finite / not positive",
}


class LinearKalmanFilter:
    """Linear Kalman filter for body position, velocity and foot positions, eq. (21)–(23).

    State (18): body position (3), body velocity (3), foot positions FR, FL, HR, HL (4 × 3),
    all in the world frame. See the module docstring for the model, the noise and the
    de-weighting of untrusted feet.
    """

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = c = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self.params = estimator_params(c)
        """The (1,) :data:`ESTIMATOR_PARAMS` record the compiled step reads."""
        flat_f = np.zeros(sum(int(np.prod(shape)) for _, shape in _FLOAT_FIELDS))
        flat_i = np.zeros(sum(int(np.prod(shape)) for _, shape in _INT_FIELDS), dtype=np.int64)
        self.kernel_state = (flat_f, flat_i)
        """The state as a compiled tick takes it: the flat float64 and int64 arrays of
        :data:`KALMAN_LAYOUT` (:func:`kalman_views` restores the :class:`KalmanState`)."""
        self.filter_state = KalmanState(
            **_flat_views(flat_f, _FLOAT_FIELDS), **_flat_views(flat_i, _INT_FIELDS)
        )
        """The :class:`KalmanState` that the compiled step updates (views of ``kernel_state``)."""
        fs = self.filter_state
        fs.P[:] = np.eye(_NX) * c.initial_covariance
        fs.ia[:], fs.ib[:] = _measurement_structure()
        fs = self.filter_state
        self._x, self._P, self._u = fs.x, fs.P, fs.u
        self._default_height = np.full(4, c.foot_radius)
        self._feet_pending = True
        self.numerical_resets = 0
        """Times a numerical failure was caught and the filter re-initialised."""
        self.last_failure = ""
        """Why the last numerical reset happened ('' if never)."""
        self.measurement_rows = 0
        """Rows of the measurement used at the last tick (12 to 28)."""
        self.reset()

    def reset(self, position=None, foot_positions=None, velocity=None) -> None:
        """Re-initialise: state to the given values, covariance to P₀ = ``initial_covariance``·I.

        ``position`` (3,) defaults to the origin, ``velocity`` (3,) to zero. With
        ``foot_positions=None`` the feet are placed from the first update's kinematics,
        p_i = p_b + R p_rel,i, so that the first update does not move the body.
        """
        p = np.zeros(3) if position is None else _as_array(position, (3,), "position")
        v = np.zeros(3) if velocity is None else _as_array(velocity, (3,), "velocity")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"position must be finite, got {position!r}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be finite, got {velocity!r}")
        self._x[:] = 0.0
        self._x[0:3] = p
        self._x[3:6] = v
        if foot_positions is None:
            self._feet_pending = True
        else:
            f = _as_array(foot_positions, (4, 3), "foot_positions")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"foot_positions must be finite, got {foot_positions!r}")
            self._x[6:] = f.ravel()
            self._feet_pending = False
        self._P[:] = 0.0
        self._P[np.diag_indices(_NX)] = self.config.initial_covariance

    def update(
        self, R, accel_body, omega_body, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> None:
        """Predict with the accelerometer and update with the leg kinematics, one tick.

        Args:
            R: (3, 3) body → world rotation from the orientation filter.
            accel_body: (3,) accelerometer specific force, body frame, m/s².
            omega_body: (3,) gyro, body frame, rad/s.
            p_rel_body: (4, 3) foot positions relative to the body, body frame (kinematics).
            v_rel_body: (4, 3) foot velocities relative to the body, body frame (J q̇).
            trust: (4,) per-foot trust in [0, 1] (1 stance, 0 swing).
            contact_height: (4,) world z of each foot's centre when in contact; ``None``:
                flat ground at z = 0, h_i = foot_radius.
            height_trust: (4,) weight in [0, 1] of each contact-height residual; ``None``:
                the same as ``trust``. Pass 0 for a foot whose ground height is unknown.
        """
        rot = _as_array(R, (3, 3), "R")
        a = _as_array(accel_body, (3,), "accel_body")
        w = _as_array(omega_body, (3,), "omega_body")
        pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
        vr = _as_array(v_rel_body, (4, 3), "v_rel_body")
        tr = _as_array(trust, (4,), "trust")
        h = (
            self._default_height
            if contact_height is None
            else _as_array(contact_height, (4,), "contact_height")
        )
        ht = tr if height_trust is None else _as_array(height_trust, (4,), "height_trust")
        if not np.all(np.isfinite(rot)):
            raise ValueError(f"R must be finite, got {R!r}")
        code = _first_bad(w, a, pr, vr, tr, h, ht)
        if code:
            names = {
                "gyro": omega_body,
                "accel": accel_body,
                "p_rel_body": p_rel_body,
                "v_rel_body": v_rel_body,
                "trust": trust,
                "contact_height": contact_height,
                "height_trust": height_trust,
            }
            if code == 1:
                raise ValueError(f"omega_body must be finite, got {omega_body!r}")
            if code == 2:
                raise ValueError(f"accel_body must be finite, got {accel_body!r}")
            _raise_bad(code, names)
        self._update_unchecked(rot, a, w, pr, vr, tr, h, ht)

    def _update_unchecked(self, rot, accel, omega, p_rel, v_rel, trust, height, htrust) -> None:
        u = self._u
        g = self.config.gravity
        # u = R a_b + a_g (the KF input, eq. 22)
        np.dot(rot, accel, out=u)
        u[2] -= g
        if self._feet_pending:
            self._place_feet(rot, p_rel)
        code, m = _kf_step(self.filter_state, self.params, rot, omega, p_rel, v_rel, trust, htrust, height)
        self.measurement_rows = m
        if code:
            self._recover(_KF_FAILURES[code], rot, p_rel)

    def _place_feet(self, rot: np.ndarray, p_rel: np.ndarray) -> None:
        self._x[6:] = (self._x[0:3] + p_rel @ rot.T).ravel()
        self._feet_pending = False

    def _recover(self, reason: str, rot: np.ndarray, p_rel: np.ndarray) -> None:
        """Safe re-initialisation after a numerical failure (never raises)."""
        self.numerical_resets += 1
        self.last_failure = reason
        p = self._x[0:3].copy()
        v = self._x[3:6].copy()
        if not np.all(np.isfinite(p)):
            p[:] = 0.0
        if not np.all(np.isfinite(v)):
            v[:] = 0.0
        self._x[:] = 0.0
        self._x[0:3] = p
        self._x[3:6] = v
        self._P[:] = 0.0
        self._P[np.diag_indices(_NX)] = self.config.initial_covariance
        self._place_feet(rot, p_rel)

    @property
    def position(self) -> np.ndarray:
        """(3,) body position, world frame (a copy)."""
        return self._x[0:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        """(3,) body velocity, world frame (a copy)."""
        return self._x[3:6].copy()

    @property
    def foot_positions(self) -> np.ndarray:
        """(4, 3) foot positions, world frame (a copy)."""
        return self._x[6:].reshape(4, 3).copy()

    @property
    def state(self) -> np.ndarray:
        """(18,) full state (a copy)."""
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """(18, 18) state covariance (a copy)."""
        return self._P.copy()
