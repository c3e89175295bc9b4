"""Two-stage state estimator of the Cheetah 3, paper Sec. III-H, eq. (19)–(23).

Stage 1, :class:`OrientationFilter`: a complementary filter on SO(3) (paper eq. 19–20)::

    Ṙ = R [ω_b + κ ω_corr]×,     ω_corr = (a_b / ‖a_b‖) × Rᵀ e_z,
    κ  = κ_ref · max(min(1, 1 − |‖a_b‖ − g| / g), 0).

The gyro gives the fast orientation dynamics; the accelerometer's gravity bias pulls roll
and pitch back at the slow rate κ (time constant ≈ 1/κ; 10 s with the paper's κ_ref = 0.1).
Yaw is not observable and drifts with the gyro bias.

*Interpretation of eq. (20).* The paper writes ``‖a_b − g‖ / g``, subtracting a scalar from
a vector; we read it as the magnitude difference ``|‖a_b‖ − g| / g`` (the MIT code does the
same), so that κ = κ_ref when the accelerometer reads exactly one g and κ = 0 at 0 g or 2 g.

Stage 2, :class:`LinearKalmanFilter`: a linear Kalman filter on 18 states
``x = (p_b, v_b, p_1, …, p_4)`` (body position, body velocity and the four foot positions,
all in the world frame), process model eq. (21)–(23)::

    ṗ_b = v_b,    v̇_b = R a_b + a_g + w_v,    ṗ_i = w_pi,

with ``u = R a_b + a_g`` taken as the input, and per foot the residuals of Sec. III-H::

    e_p,i = (p_i − p_b) − R p_rel,i                       (leg kinematics, position)
    e_v,i = (−v_b) − R (ω_b × p_rel,i + ṗ_rel,i)          (stance foot does not move)
    e_h,i = p_i,z − h_i                                   (contact height)

Discretisation at ``dt`` (Bloesch et al. 2012, ref. [20]; MIT code): the mean uses the exact
zero-order hold of the constant input, ``p⁺ = p + dt v + dt²/2 u``, ``v⁺ = v + dt u`` (the MIT
code drops the dt²/2 term, a 5e-7·u m difference per tick). The covariance uses the MIT
code's diagonal process noise::

    Q_p = σ_p · dt / 20,   Q_v = σ_v · dt · 9.8 / 20,   Q_foot = σ_f · dt,

and its measurement noise ``R_p = σ_pos``, ``R_v = σ_vel``, ``R_h = σ_h``. The MIT
"noise" parameters are therefore used exactly as the MIT code uses them: as *variances*
(multiplied onto identity blocks, never squared), with the process noise scaled by dt and
the measurement noise not scaled. The numbers are those of REFERENCE.md (MIT code).

De-weighting (paper Sec. III-H, MIT code): each foot carries a trust ∈ [0, 1] (1 fully
trusted, 0 in swing). With ``f = 1 + (1 − trust) · k`` the foot's process noise and its
velocity and height measurement noises are multiplied by ``f``. As in the MIT code the
position residual is *not* inflated by default (``untrusted_position_inflation = 0``): with
its process noise inflated the swing foot's state then keeps tracking the kinematic foot
position, so a touchdown starts consistent, while the body learns almost nothing from that
foot. A velocity or height row whose weight is exactly 0 is left out of the update (the
limit of infinite inflation), so the measurement has up to 28 rows.

The covariance update ``P⁺ = P⁻ − Wᵀ W`` with ``W = L⁻¹ C P⁻`` (``S = L Lᵀ``, Cholesky) is the
standard Kalman update written in a form that is symmetric by construction. Unlike the MIT
code we do not zero the x–y position cross-covariances when they grow (that heuristic makes
the filter inconsistent); the absolute x, y position and the common x–y position of the feet
are unobservable and their variance grows slowly, which float64 handles for far longer
than any episode.

Non-finite numbers: bad *inputs* (NaN, inf, wrong shape, trust outside [0, 1]) raise
``ValueError`` before any state changes. A numerical failure inside the filter (Cholesky
failure, non-finite state) never raises: the filter re-initialises itself safely and counts
the event in ``numerical_resets`` (with the reason in ``last_failure``).

Hot paths are numba kernels (``njit(cache=True)``) working on preallocated buffers.
"""

from cheetah3_gym.controllers.estimation.checks import _first_bad as _first_bad  # the tick's check
from cheetah3_gym.controllers.estimation.fused import StateEstimator, estimator_step
from cheetah3_gym.controllers.estimation.ground_truth import GroundTruthEstimator
from cheetah3_gym.controllers.estimation.kalman import KalmanState, LinearKalmanFilter
from cheetah3_gym.controllers.estimation.orientation import OrientationFilter, OrientationState
from cheetah3_gym.controllers.estimation.records import (
    ESTIMATOR_PARAMS,
    EstimatorConfig,
    StateEstimate,
    estimator_params,
)
from cheetah3_gym.controllers.estimation.rotations import (
    kappa_schedule,
    quaternion_from_rotation,
    quaternion_from_rpy,
    rotation_from_quaternion,
    rpy_from_quaternion,
)

__all__ = [
    "ESTIMATOR_PARAMS",
    "EstimatorConfig",
    "GroundTruthEstimator",
    "KalmanState",
    "LinearKalmanFilter",
    "OrientationFilter",
    "OrientationState",
    "StateEstimate",
    "StateEstimator",
    "estimator_params",
    "estimator_step",
    "kappa_schedule",
    "quaternion_from_rotation",
    "quaternion_from_rpy",
    "rotation_from_quaternion",
    "rpy_from_quaternion",
]
