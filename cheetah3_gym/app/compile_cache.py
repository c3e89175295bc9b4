"""Whether the numba kernels that a run compiles are compiled and cached on this machine yet.

The kernels use numba's on-disk cache (``cache=True``): the first run after an install
(or a change to a kernel's source file) compiles them, about half a minute, and every later
process loads them in milliseconds. ``cold_kernels(config)`` names those that the run of
``config`` compiles at its first tick and that have no fresh cache entry, so that a run says
that it is compiling (and warms up before it times anything) only when it is.

A kernel called from another compiled kernel is compiled, and cached, with its caller.
Kernels that only some runs reach are listed apart: the convex MPC's (its QP's assembly,
its ticks between solves in a walking gait, and its own QP solver, not used by the OSQP
backend) and the balance QP's (with the support
polygon of eq. 10-15, every tick of ``controller="qp"``; its own active-set solver, not used
by the OSQP backend). An MPC run reaches the balance QP and the support polygon only in a
fallback or when a standing manoeuvre begins, after the warm-up, so they are not listed for
it: the notice speaks only of what the warm-up compiles.
"""

from __future__ import annotations

import importlib

from cheetah3_gym.controllers.gait import GAITS
from cheetah3_gym.controllers.locomotion_config import LocomotionConfig

#: (module, kernel) that every run compiles at its first tick: one per compiled module of
#: the tick.
KERNELS = (
    ("cheetah3_gym.plant.actuators", "leg_kernel"),
    ("cheetah3_gym.plant.simulator", "_physics_steps"),
    ("cheetah3_gym.plant.kinematics", "leg_fk_jacobian"),
    ("cheetah3_gym.controllers.estimation.fused", "estimator_step"),
    ("cheetah3_gym.controllers.contact", "foot_forces_kernel"),
    ("cheetah3_gym.controllers.swing", "leg_commands_kernel"),
    ("cheetah3_gym.controllers.swing", "leg_dynamics_kernel"),
    ("cheetah3_gym.controllers.locomotion_kernels", "_feet_in_world"),
    ("cheetah3_gym.controllers.locomotion_kernels", "_sense_kernel"),
    ("cheetah3_gym.controllers.locomotion_kernels", "_contact_kernel"),
    ("cheetah3_gym.controllers.locomotion_kernels", "_sense_contact_kernel"),
    ("cheetah3_gym.controllers.estimation.rotations", "_quat_to_rot"),
    ("cheetah3_gym.controllers.gait", "_outputs"),
    ("cheetah3_gym.controllers.posture", "_fit_plane_kernel"),
    ("cheetah3_gym.controllers.swing", "tick_commands_kernel"),
    ("cheetah3_gym.controllers.command", "_update_kernel"),
)

#: (module, kernel) that every run of ``controller="mpc"`` compiles: the MPC's QP assembly,
#: its contact table and its reference trajectory.
MPC_KERNELS = (
    ("cheetah3_gym.controllers.convex_mpc", "_build_qp"),
    ("cheetah3_gym.controllers.qp", "scatter_blocks"),
    ("cheetah3_gym.controllers.gait", "_predict"),
    ("cheetah3_gym.controllers.command", "_trajectory_kernel"),
    ("cheetah3_gym.controllers.ground_forces", "mpc_inputs"),
)

#: (module, kernel) that every run of ``controller="mpc"`` in a walking gait compiles from its
#: second tick on: the whole tick between MPC solves in one call. A standing gait's ticks
#: take the Python steps.
MPC_WALKING_KERNELS = (("cheetah3_gym.controllers.locomotion_kernels", "_mpc_walk_kernel"),)

#: (module, kernel) of the convex MPC's dense active-set QP solver: compiled by runs of
#: ``controller="mpc"`` with ``MPCConfig.solver == "active_set"`` (the default).
ACTIVE_SET_KERNELS = (("cheetah3_gym.controllers.qp.active_set", "solve_scaled"),)

#: (module, kernel) that every run of ``controller="qp"`` compiles: the balance QP's desired
#: wrench (eq. 2-3) and the support polygon (eq. 10-15).
QP_KERNELS = (
    ("cheetah3_gym.controllers.balance_qp", "_desired_wrench_kernel"),
    ("cheetah3_gym.controllers.support_polygon", "_polygon_kernel"),
)

#: (module, kernel) of the balance QP's active-set backend (eq. 4 assembled, solved and
#: projected in one call; the tick's, with the support polygon and eq. 2-3 before it):
#: compiled by runs of ``controller="qp"`` whose ``BalanceConfig.solver`` is
#: ``"active_set"`` (``balance_solver="auto"``'s choice).
BALANCE_ACTIVE_SET_KERNELS = (
    ("cheetah3_gym.controllers.balance_qp", "_solve_active_set"),
    ("cheetah3_gym.controllers.balance_qp", "_balance_tick_kernel"),
)


def run_kernels(config=None) -> tuple[tuple[str, str], ...]:
    """(module, kernel) that a run of ``config`` (a ``LocomotionConfig``; None: the default
    run, the MPC trot) compiles at its first tick."""
    if config is None:
        config = LocomotionConfig()
    if config.controller == "mpc":
        walking = () if GAITS[config.gait].is_standing else MPC_WALKING_KERNELS
        return (
            KERNELS
            + MPC_KERNELS
            + walking
            + (ACTIVE_SET_KERNELS if config.mpc.solver == "active_set" else ())
        )
    balance = BALANCE_ACTIVE_SET_KERNELS if config.balance.solver == "active_set" else ()
    return KERNELS + QP_KERNELS + balance


def cold_kernels(config=None) -> list[str]:
    """``module.kernel`` names of :func:`run_kernels` ``(config)`` without a fresh on-disk
    cache entry (none, or one for an older source file or another numba version)."""
    cold = []
    for module, name in run_kernels(config):
        fn = getattr(importlib.import_module(module), name, None)
        cache_file = getattr(getattr(fn, "_cache", None), "_cache_file", None)
        if cache_file is None or not cache_file._load_index():
            cold.append(f"{module}.{name}")
    return cold
