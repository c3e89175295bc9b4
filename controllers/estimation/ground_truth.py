"""The ground-truth estimator (ablation ``estimator=ground-truth``): the simulator's true
state behind the estimator's interface."""

from __future__ import annotations

import numpy as np

from cheetah3_gym.controllers.estimation.checks import _as_array, _check_all
from cheetah3_gym.controllers.estimation.kalman import LinearKalmanFilter
from cheetah3_gym.controllers.estimation.orientation import OrientationState
from cheetah3_gym.controllers.estimation.records import EstimatorConfig, StateEstimate
from cheetah3_gym.controllers.estimation.rotations import _quat_to_rot, _quat_to_rpy
from cheetah3_gym.plant.params import Cheetah3Params


class GroundTruthEstimator:
    """Drop-in replacement that returns the simulator's true state (ablation
    ``estimator=ground-truth``). Same ``reset``/``update`` signatures as
    :class:`StateEstimator`; the sensor inputs are checked but ignored, except that foot
    positions are p_b + R p_rel_body unless the truth gives them."""

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self._default_height = np.full(4, self.config.foot_radius)
        self.numerical_resets = 0
        idle = LinearKalmanFilter(self.config)
        self._kernel_state = (
            tuple(OrientationState(np.array([1.0, 0.0, 0.0, 0.0]), np.eye(3))),
            idle.kernel_state,
            idle.params,
        )
        self._clear()

    def _clear(self) -> None:
        self._has_truth = False
        self._p = np.zeros(3)
        self._v = np.zeros(3)
        self._v_prev = None
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._rot = np.eye(3)
        self._w = np.zeros(3)
        self._feet = None
        self._acc = np.zeros(3)

    def reset(
        self, accel=None, position=None, p_rel_body=None, yaw: float = 0.0, quaternion=None, velocity=None
    ) -> None:
        """Forget the truth; ``set_truth`` must be called before the next ``update``."""
        self._clear()

    def set_truth(
        self, position, velocity, quaternion, omega_body, foot_positions=None, acceleration_world=None
    ) -> None:
        """Set the true state: position (3,) world, velocity (3,) world, quaternion (4,)
        (w, x, y, z) body → world, omega_body (3,) body frame; optionally foot_positions
        (4, 3) world and acceleration_world (3,) (default: the difference of successive
        velocities over ``config.dt``, so call this once per tick)."""
        p = _as_array(position, (3,), "position")
        v = _as_array(velocity, (3,), "velocity")
        q = _as_array(quaternion, (4,), "quaternion")
        w = _as_array(omega_body, (3,), "omega_body")
        for name, arr, raw in (
            ("position", p, position),
            ("velocity", v, velocity),
            ("quaternion", q, quaternion),
            ("omega_body", w, omega_body),
        ):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {raw!r}")
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise ValueError(f"quaternion must be non-zero, got {quaternion!r}")
        self._p = p.copy()
        self._q = q / n
        _quat_to_rot(self._q, self._rot)
        self._w = w.copy()
        if foot_positions is not None:
            f = _as_array(foot_positions, (4, 3), "foot_positions")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"foot_positions must be finite, got {foot_positions!r}")
            self._feet = f.copy()
        else:
            self._feet = None
        if acceleration_world is not None:
            acc = _as_array(acceleration_world, (3,), "acceleration_world")
            if not np.all(np.isfinite(acc)):
                raise ValueError(f"acceleration_world must be finite, got {acceleration_world!r}")
            self._acc = acc.copy()
        elif self._v_prev is not None:
            self._acc = (v - self._v_prev) / self.config.dt
        else:
            self._acc = np.zeros(3)
        self._v = v.copy()
        self._v_prev = v.copy()
        self._has_truth = True

    fused_ready = False
    """The compiled tick never steps this estimator: :meth:`finish_fused` reads the truth."""

    @property
    def kernel_state(self) -> tuple:
        """Placeholder states of :class:`StateEstimator`'s types, so that the controller's
        compiled tick takes either estimator (it never steps these)."""
        return self._kernel_state

    def finish_fused(
        self, stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world
    ) -> StateEstimate:
        """The controller tick's estimate (the interface of :meth:`StateEstimator.finish_fused`):
        the truth last given to :meth:`set_truth`, the inputs checked."""
        return self.update(g, a, pr, vr, tr, h, ht)

    def update_trusted(self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust):
        """:meth:`update` (the same checks: this estimator is not on the hot path)."""
        return self.update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)

    def update(
        self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> StateEstimate:
        """Return the true state last given to ``set_truth`` (inputs checked, then ignored)."""
        _, _, pr, _, _, _, _ = _check_all(
            gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, self._default_height
        )
        if not self._has_truth:
            raise RuntimeError("GroundTruthEstimator.set_truth must be called before update")
        feet = self._feet if self._feet is not None else self._p + pr @ self._rot.T
        rpy = np.empty(3)
        _quat_to_rpy(self._q, rpy)
        return StateEstimate(
            position=self._p.copy(),
            velocity=self._v.copy(),
            rotation=self._rot.copy(),
            quaternion=self._q.copy(),
            rpy=rpy,
            omega_world=self._rot @ self._w,
            omega_body=self._w.copy(),
            foot_positions=np.array(feet, dtype=float),
            acceleration_world=self._acc.copy(),
        )
