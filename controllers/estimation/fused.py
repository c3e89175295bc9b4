"""Both estimator stages as one compiled step per tick (:func:`estimator_step`) and the
two-stage estimator of paper Sec. III-H (:class:`StateEstimator`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.controllers.estimation.checks import _as_array, _check_all, _first_bad
from cheetah3_gym.controllers.estimation.kalman import _KF_FAILURES, LinearKalmanFilter, _kf_step
from cheetah3_gym.controllers.estimation.orientation import (
    OrientationFilter,
    _orientation_step,
)
from cheetah3_gym.controllers.estimation.records import EstimatorConfig, StateEstimate
from cheetah3_gym.controllers.estimation.rotations import _quat_to_rpy
from cheetah3_gym.plant.params import Cheetah3Params


@njit(cache=True)
def estimator_step(orientation, kf, prm, gyro, accel, p_rel, v_rel, trust, htrust, height, rpy, omega_world):
    """Both stages of one tick in one call (the orientation filter of eq. 19–20 on
    ``orientation``, an :class:`OrientationState`, then the KF of eq. 21–23 on ``kf``, a
    :class:`KalmanState`), for inputs already checked; ``prm`` a (1,)
    :data:`ESTIMATOR_PARAMS` record. Returns (stage, code, rows, κ): stage 0 when the
    orientation went non-finite (nothing else done: the caller re-initialises it and runs
    the KF itself), else 1 with the KF's (code, rows) of ``_kf_step``; ``rpy`` and
    ``omega_world`` = R ω_b are written on success."""
    q, rot, u = orientation.quaternion, orientation.rotation, kf.u
    p = prm[0]
    g = p.gravity
    kappa = _orientation_step(q, gyro, accel, p.dt, p.kappa_ref, g, rot)
    if not math.isfinite(q[0] + q[1] + q[2] + q[3]):
        return 0, 0, 0, kappa
    for i in range(3):
        u[i] = rot[i, 0] * accel[0] + rot[i, 1] * accel[1] + rot[i, 2] * accel[2]
    u[2] -= g
    code, m = _kf_step(kf, prm, rot, gyro, p_rel, v_rel, trust, htrust, height)
    _quat_to_rpy(q, rpy)
    for i in range(3):
        omega_world[i] = rot[i, 0] * gyro[0] + rot[i, 1] * gyro[1] + rot[i, 2] * gyro[2]
    return 1, code, m, kappa


ESTIMATE_RECORD_SIZE = 43
"""Length of the flat record of one :class:`StateEstimate` (:func:`estimate_from_record`):
position (3), velocity (3), rotation (9, row-major), quaternion (4), rpy (3), ω world
(3), ω body (3), foot positions (12, row-major) and the world acceleration (3)."""

RPY_SLICE = slice(19, 22)
"""Where rpy lies in an estimate record (:data:`ESTIMATE_RECORD_SIZE`)."""

OMEGA_WORLD_SLICE = slice(22, 25)
"""Where ω world lies in an estimate record (:data:`ESTIMATE_RECORD_SIZE`)."""


@njit(cache=True)
def write_estimate_record(orientation, kf, gyro, record):
    """The estimate of the state after :func:`estimator_step` into ``record`` (see
    :data:`ESTIMATE_RECORD_SIZE`), all but rpy and ω world, which the step writes into
    their slices itself: p_b, v_b and the feet from the KF state, R and q from the
    orientation filter's, ω_b = the gyro reading, and the KF's input u = R a_b + a_g."""
    x, u = kf.x, kf.u
    rot, q = orientation.rotation, orientation.quaternion
    for i in range(6):
        record[i] = x[i]
    for i in range(3):
        for j in range(3):
            record[6 + 3 * i + j] = rot[i, j]
    for i in range(4):
        record[15 + i] = q[i]
    for i in range(3):
        record[25 + i] = gyro[i]
        record[40 + i] = u[i]
    for i in range(12):
        record[28 + i] = x[6 + i]


# The estimate record's other fields, their slices built once (not every tick).
_POS, _VEL, _ROT, _QUAT, _OMEGA_B, _FEET, _ACC = (
    slice(a, b) for a, b in ((0, 3), (3, 6), (6, 15), (15, 19), (25, 28), (28, 40), (40, 43))
)


def estimate_from_record(record: np.ndarray) -> StateEstimate:
    """The :class:`StateEstimate` whose arrays are views into ``record``, a fresh (43,)
    array (:data:`ESTIMATE_RECORD_SIZE`): one allocation per tick instead of one per field.
    The fields in their declared order, positionally (a quarter faster than by keyword,
    every tick): position, velocity, rotation, quaternion, rpy, ω world, ω body, feet,
    acceleration."""
    return StateEstimate(
        record[_POS],
        record[_VEL],
        record[_ROT].reshape(3, 3),
        record[_QUAT],
        record[RPY_SLICE],
        record[OMEGA_WORLD_SLICE],
        record[_OMEGA_B],
        record[_FEET].reshape(4, 3),
        record[_ACC],
    )


class StateEstimator:
    """Two-stage estimator of paper Sec. III-H: orientation filter, then the linear KF."""

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self.orientation = OrientationFilter(self.config)
        self.kf = LinearKalmanFilter(self.config)
        self._default_height = np.full(4, self.config.foot_radius)
        self._kernel_state = (
            tuple(self.orientation.filter_state),
            self.kf.kernel_state,
            self.kf.params,
        )

    def reset(
        self, accel=None, position=None, p_rel_body=None, yaw: float = 0.0, quaternion=None, velocity=None
    ) -> None:
        """Re-initialise both stages.

        Orientation: ``quaternion`` if given, else roll/pitch from ``accel`` and ``yaw``
        (``accel=None``: from the first update's reading). Position: ``position`` (default
        origin); velocity: ``velocity`` (default zero). Feet: p_b + R p_rel_body when both
        the orientation and ``p_rel_body`` are known now, else from the first update.
        """
        self.orientation.reset(accel=accel, yaw=yaw, quaternion=quaternion)
        feet = None
        if p_rel_body is not None and self.orientation._initialised:
            pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
            if not np.all(np.isfinite(pr)):
                raise ValueError(f"p_rel_body must be finite, got {p_rel_body!r}")
            p0 = np.zeros(3) if position is None else _as_array(position, (3,), "position")
            feet = p0 + pr @ self.orientation._rot.T
        self.kf.reset(position=position, foot_positions=feet, velocity=velocity)

    def update(
        self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> StateEstimate:
        """One 1 kHz tick: gyro (3,) rad/s, accel (3,) m/s² (body-frame specific force),
        leg kinematics p_rel_body / v_rel_body (4, 3) body frame, trust (4,) in [0, 1],
        contact_height (4,) world z of the foot centres (None: flat ground), height_trust
        (4,) (None: = trust). Returns the new :class:`StateEstimate`."""
        g, a, pr, vr, tr, h, ht = _check_all(
            gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, self._default_height
        )
        return self._update_arrays(g, a, pr, vr, tr, h, ht)

    def update_trusted(self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust):
        """:meth:`update` for callers that pass C-contiguous float64 arrays of the right
        shapes (the controller's own tick): only the values are checked (non-finite ones
        raise the same errors), in the compiled call, not the types and shapes."""
        code = _first_bad(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        if code:
            return self.update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        return self._update_arrays(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)

    def _update_arrays(self, g, a, pr, vr, tr, h, ht) -> StateEstimate:
        o, kf = self.orientation, self.kf
        rpy = np.empty(3)
        omega_world = np.empty(3)
        if o._initialised and not kf._feet_pending:
            # Both stages in one compiled call (the common tick).
            stage, code, rows, kappa = estimator_step(
                o.filter_state, kf.filter_state, kf.params, g, a, pr, vr, tr, ht, h, rpy, omega_world
            )
            return self.finish_fused(stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world)
        o._update_unchecked(g, a)
        kf._update_unchecked(o._rot, a, g, pr, vr, tr, h, ht)
        _quat_to_rpy(o._q, rpy)
        np.dot(o._rot, g, out=omega_world)
        return self._estimate(g, rpy, omega_world)

    @property
    def fused_ready(self) -> bool:
        """Both stages can run as one compiled call (:func:`estimator_step`) this tick: the
        orientation is initialised and the KF's feet are placed."""
        return self.orientation._initialised and not self.kf._feet_pending

    @property
    def kernel_state(self) -> tuple:
        """The orientation state as a plain tuple, the KF's ``kernel_state`` (its flat
        arrays) and the parameter record: what a compiled caller takes and turns into
        :func:`estimator_step`'s arguments (numba unboxes plain tuples of few arrays
        faster than NamedTuples of many)."""
        return self._kernel_state

    def finish_fused(
        self, stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world
    ) -> StateEstimate:
        """After :func:`estimator_step` (here or inside the controller's compiled tick),
        with its results (stage, code, rows, κ): the rare recoveries, then the estimate.
        ``stage`` −1: the caller did not step (the stages run here); 0: the orientation went non-finite
        (only with absurd rates): re-initialise it and run the KF alone, never raising
        inside a run; a KF failure ``code``: the KF's own recovery."""
        if stage == -1:  # the caller's kernel did not step the estimator (not fused_ready)
            return self._update_arrays(g, a, pr, vr, tr, h, ht)
        o, kf = self.orientation, self.kf
        o.kappa = kappa
        if stage == 0:
            o.numerical_resets += 1
            o._initialise_from(a)
            kf._update_unchecked(o._rot, a, g, pr, vr, tr, h, ht)
            _quat_to_rpy(o._q, rpy)
            np.dot(o._rot, g, out=omega_world)
        else:
            kf.measurement_rows = rows
            if code:
                kf._recover(_KF_FAILURES[code], o._rot, pr)
        return self._estimate(g, rpy, omega_world)

    def finish_record(self, rows, kappa, record) -> StateEstimate:
        """After a clean :func:`estimator_step` (stage 1, KF code 0) whose estimate the
        caller's kernel wrote into ``record`` (:func:`write_estimate_record`): the step's
        κ and measurement rows kept, the estimate of views into ``record``."""
        self.orientation.kappa = kappa
        self.kf.measurement_rows = rows
        return estimate_from_record(record)

    def _estimate(self, g, rpy, omega_world) -> StateEstimate:
        x = self.kf._x.copy()  # one fresh copy of the KF state, its parts views into it
        return StateEstimate(
            position=x[0:3],
            velocity=x[3:6],
            rotation=self.orientation._rot.copy(),
            quaternion=self.orientation._q.copy(),
            rpy=rpy,
            omega_world=omega_world,
            omega_body=g.copy(),
            foot_positions=x[6:].reshape(4, 3),
            acceleration_world=self.kf._u.copy(),
        )

    @property
    def numerical_resets(self) -> int:
        """Numerical failures caught by either stage."""
        return self.orientation.numerical_resets + self.kf.numerical_resets
