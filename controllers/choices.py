"""The reference stack's named choices, in one place and importing nothing, so that the
envs' validators and the command line's parsers use them without loading numba.

``LocomotionConfig`` validates its ``controller``, ``estimator`` and ``knees`` against them;
the envs and ``cheetah3 run`` offer exactly these.
"""

#: Force control: ``"mpc"`` (convex MPC, Di Carlo et al. 2018) or ``"qp"`` (the balance QP,
#: paper eq. (4)).
CONTROLLERS = ("mpc", "qp")
#: State estimation: the Kalman filter (paper Sec. III-A) or the simulator's ground truth.
ESTIMATORS = ("kalman", "ground-truth")
#: Knee direction of the legs' nominal posture (paper Fig. 6a: both work).
KNEES = ("forward", "backward")

__all__ = ["CONTROLLERS", "ESTIMATORS", "KNEES"]
