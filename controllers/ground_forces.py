"""Ground-force control of the reference controller and its fallbacks: the convex MPC
(Sec. III-D, eq. 5) re-planned at 30 Hz and on contact events, an old plan reused, the
balance QP (Sec. III-C, eq. 1-4) with the support polygon's CoM target (Sec. III-F), and
the safe joint-PD stand; a base of ``LocomotionController`` over its state."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.plant.params import GRAVITY
from cheetah3_gym.plant.records import LegCommand, SensorReading
from cheetah3_gym.plant.rotations import rotation_from_rpy


class GroundForces:
    """Stage 7 of the tick: planned ground reaction forces, with fallbacks that never raise."""

    def _mpc_forces(self, est, ref, foot_world, stance, roll_d, pitch_d, z_des):
        """(forces, masked): the plan's row for now, to be multiplied by the stance flags in
        the compiled leg stage (``masked``), or the fallback QP's forces (not masked)."""
        cfg = self.config
        mcfg = cfg.mpc
        replan = (
            self._plan is None
            or self.tick % cfg.mpc_interval == 0
            or (cfg.replan_on_contact_change and stance.tobytes() != self._last_stance.tobytes())
        )
        r_feet = None
        if replan:
            x_ref = self.command_filter.trajectory(mcfg.horizon, mcfg.dt, z_des, roll_d, pitch_d)
            x0, r_feet, table, r_h = mpc_inputs(
                (est.rpy, est.position, est.omega_world, est.velocity),
                foot_world,
                self.footholds,
                stance,
                ref.velocity_world,
                self.gait.contact_table(mcfg.horizon, mcfg.dt),
                mcfg.dt,
            )
            sol = self.mpc.solve(x0, x_ref, r_h, table)
            d = self.diagnostics
            d.mpc_solves += 1
            d.mpc_solve_times_s.append(sol.solve_time_s)
            d.mpc_status = sol.status
            if sol.success and np.isfinite(sol.forces).all():
                self._plan = sol.force_plan.copy()
                self._plan_start = self.tick
            else:
                d.mpc_failures += 1
        if self._plan is None or self.tick - self._plan_start > cfg.max_plan_age:
            if r_feet is None:
                r_feet = foot_world - est.position
            return self._fallback_qp(est, ref, r_feet, foot_world, stance, roll_d, pitch_d, z_des), False
        age = self.tick - self._plan_start
        if age >= cfg.mpc_interval:
            self.diagnostics.plan_reuses += 1
            self.diagnostics.force_source = "mpc_reused"
        else:
            self.diagnostics.force_source = "mpc"
        k = min(int(age * self.dt / mcfg.dt), mcfg.horizon - 1)
        return self._plan[k], True

    def _fallback_qp(self, est, ref, r_feet, foot_world, stance, roll_d, pitch_d, z_des):
        self.diagnostics.qp_fallbacks += 1
        # The polygon sees the feet as the CoM plus their lever arms (``r_feet``, the MPC's).
        forces = self._qp_forces(
            est, ref, (est.position + r_feet, foot_world), stance, roll_d, pitch_d, z_des
        )
        self.diagnostics.force_source = "qp_fallback"
        return forces

    def _qp_forces(self, est, ref, feet, stance, roll_d, pitch_d, z_des):
        """The balance QP's forces (4, 3) (Sec. III-C, eq. 1-4) for the support polygon's CoM
        target (Sec. III-F, eq. 10-15), or None when its solver failed with non-finite
        forces. ``feet`` = (the feet the polygon sees, the feet whose lever arms enter eq. 1),
        world frame. With the active set, one compiled call (``BalanceController.tick_forces``;
        the forces are reused by the next tick); with OSQP, or for the error of a non-finite
        input, the same steps through ``BalanceController.compute_trusted``."""
        gait = self.gait
        limb = self.limb
        if limb is None:
            phase, scheduled = gait.phase, gait.scheduled_contact
        else:  # the free leg as the polygon sees it (controllers.limb)
            phase, scheduled = limb.poly_phase, limb.poly_scheduled
        v = ref.velocity_world
        # The support polygon sets the CoM target in the direction of travel only when the
        # robot is not commanded to move; with a velocity command, the reference position
        # leads and the polygon biases it (paper Sec. III-F).
        moving = math.hypot(v[0], v[1]) > 1e-3
        balance = self.balance
        tick = None
        if balance.compiled_tick:
            tick = balance.tick_forces(
                feet,
                (phase, scheduled, stance),
                (est.position, est.velocity, est.rotation, est.omega_world),
                (ref.position_xy, v, ref.yaw, ref.yaw_rate, roll_d, pitch_d, z_des, moving),
                self._polygon.kernel_args,
            )
        if tick is None:
            tick = self._qp_forces_checked(
                est, ref, feet, phase, scheduled, stance, roll_d, pitch_d, z_des, moving
            )
        forces, status, text, elapsed = tick
        d = self.diagnostics
        d.qp_solves += 1
        d.qp_solve_times_s.append(elapsed)
        d.qp_status = text
        d.force_source = "qp"
        if status:
            d.qp_failures += 1
            if not np.isfinite(forces).all():
                return None
        return forces

    def _qp_forces_checked(self, est, ref, feet, phase, scheduled, stance, roll_d, pitch_d, z_des, moving):
        """``_qp_forces``' steps in Python around ``BalanceController.compute_trusted``
        (OSQP's path; raises the error of a non-finite input): (forces, 0 when solved, the
        status text, the solve's wall time)."""
        polygon_feet, foot_world = feet
        com_xy = self._polygon.update(polygon_feet, phase, scheduled)  # eq. (10)-(15)
        p_des = np.array([ref.position_xy[0], ref.position_xy[1], z_des])
        p_des[:2] = 0.5 * (p_des[:2] + com_xy) if moving else com_xy
        R_des = rotation_from_rpy(roll_d, pitch_d, ref.yaw)
        omega_des = np.array([0.0, 0.0, ref.yaw_rate])
        sol = self.balance.compute_trusted(
            est.position,
            est.velocity,
            est.rotation,
            est.omega_world,
            p_des,
            ref.velocity_world,
            R_des,
            omega_des,
            foot_world - est.position,
            stance,
        )
        return sol.forces, 0 if sol.success else 1, sol.status, sol.solve_time_s

    def _safe_stand(self, reading: SensorReading) -> LegCommand:
        self.diagnostics.stand_fallbacks += 1
        self.diagnostics.force_source = "stand"
        cmd = self.command
        cmd.clear()
        cmd.q_des[:] = self.stand_angles.reshape(4, 3)
        cmd.kp_joint[:] = self.config.stand_kp
        cmd.kd_joint[:] = self.config.stand_kd
        self.tick += 1
        return cmd


@njit(cache=True)
def mpc_inputs(state, foot_world, footholds, stance, v_ref, contact_table, dt):
    """The MPC's inputs of a re-plan (eq. 5) in one compiled call: (x0, r_feet, contacts,
    r_h). ``state`` = (rpy, position, ω world, velocity) of the estimate; x0 (13,) is
    them and the gravity state; r_feet (4, 3) the feet ``foot_world`` minus the CoM;
    contacts (horizon, 4) the gait's predicted ``contact_table`` (bool) as 0.0/1.0 with
    row 0 this tick's ``stance``; r_h (horizon, 4, 3) the lever arms per horizon step
    ``dt`` apart: stance feet where they stand, swing feet at their planned
    ``footholds``, both relative to the CoM predicted from where it is now moving at the
    reference velocity ``v_ref`` (not to the reference position itself). Each element as
    NumPy's broadcast operations give it (``tests/controllers/test_mpc_inputs.py``)."""
    rpy, position, omega_world, velocity = state
    horizon = contact_table.shape[0]
    x0 = np.empty(13)
    for j in range(3):
        x0[j] = rpy[j]
        x0[3 + j] = position[j]
        x0[6 + j] = omega_world[j]
        x0[9 + j] = velocity[j]
    x0[12] = GRAVITY
    r_feet = np.empty((4, 3))
    feet = np.empty((4, 3))
    for i in range(4):
        for j in range(3):
            r_feet[i, j] = foot_world[i, j] - position[j]
            feet[i, j] = position[j] + r_feet[i, j] if stance[i] else footholds[i, j]
    table = np.empty((horizon, 4))
    r_h = np.empty((horizon, 4, 3))
    for k in range(horizon):
        step = k * dt
        for i in range(4):
            table[k, i] = 1.0 if (stance[i] if k == 0 else contact_table[k, i]) else 0.0
            for j in range(3):
                r_h[k, i, j] = feet[i, j] - (position[j] + step * v_ref[j])
    return x0, r_feet, table, r_h
