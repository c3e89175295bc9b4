"""The leg-level tier: encoders, velocity filter, leg-level control law, torque–speed
envelope and electrical power, fused into one numba kernel run every physics step.

The current loop (400 Hz first-order lag) and gear friction/damping live in the MuJoCo
model (``filterexact`` actuator dynamics, joint ``frictionloss`` and ``damping``); this
kernel computes what the ARM leg controllers compute (paper Sec. II-C) and what the motor
drives allow.

Per leg (paper eq. 8 with feedforward, plus the joint-PD mode):

    τ_cmd = Jᵀ [K_p (p_des − p) + K_d (v_des − v) + f_ff] + K_pj (q_des − q)
            + K_dj (q̇_des − q̇) + τ_ff + τ_res

with p, v = J q̇ from the encoders (closed-form kinematics, ``cheetah3_gym.plant.kinematics``),
then clipped to the torque–speed envelope of ``Cheetah3Params``.

Electrical power per motor, in the convention of the MIT actuator model (the constants'
documentation in ``Cheetah3Params``: ``motor_kt``, ``motor_resistance``, ``copper_loss_factor``):

    i_q = τ / (1.5 K_t N)            q-axis (peak phase) current, τ the joint torque
    P   = 1.5 R i_q² + τ ω           copper loss of three phases + mechanical power

summed over the twelve motors on the shared DC bus: a braking motor's negative mechanical
power feeds the others; the bus total is clipped at zero (no energy credited back into
the battery). The drives are lossless and the computer's 85 W is not included (paper
Sec. IV-A), so the bus power is the battery power the paper's CoT uses. The kernel takes
1.5 K_t (``K_KT``: ``Cheetah3Params.motor_torque_per_amp``) and 1.5 R (``K_RES``:
``Cheetah3Params.motor_loss_resistance``) from its constants vector.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.plant.kinematics import leg_fk_jacobian

# Indices into the packed constants vector of ``leg_kernel``.
K_L1, K_L2, K_D, K_DT, K_ENC_RES, K_VEL_ALPHA, K_KT, K_RES = range(8)
N_CONST = 8


@njit(cache=True)
def encoder_update(qpos_joints, enc_res, vel_alpha, inv_dt, state, q_enc, qd_filt):
    """Quantise the joint angles and update the filtered velocity (state: last q_enc)."""
    for j in range(12):
        q = qpos_joints[j]
        qe = math.floor(q / enc_res + 0.5) * enc_res if enc_res > 0.0 else q
        raw = (qe - state[j]) * inv_dt
        qd_filt[j] += vel_alpha * (raw - qd_filt[j])
        state[j] = qe
        q_enc[j] = qe


@njit(cache=True)
def leg_kernel(qpos, qvel, act_torque, cmd, constants, state):
    """One physics step of the leg controllers and drives.

    qpos/qvel: MuJoCo state (joints from index 7 / 6). act_torque: actuator output torque
    at the start of the step (12,). cmd: packed LegCommand (11, 4, 3). The other two are
    tuples built once by their owner (plain tuples, which numba's dispatcher types in C;
    the kernel names their fields as it unpacks them):

    * ``constants`` = (hips (4, 2), sides (4,), const (``N_CONST``,) indexed by ``K_*``,
      tau_max, w_max, w_corner, gears (3,) per joint kind): the leg geometry, the packed
      scalars and the torque–speed envelope;
    * ``state`` = (enc_state, q_enc, qd_filt, ctrl_out (12,), energy (2,)): the encoders'
      last angles, the encoder reading, the filtered velocities, the torques written for
      ``data.ctrl``, and ``energy[0]`` (battery energy, J, accumulated) and ``energy[1]``
      (last bus power, W); all updated in place.
    """
    hips, sides, const, tau_max, w_max, w_corner, gears = constants
    enc_state, q_enc, qd_filt, ctrl_out, energy = state
    l1 = const[K_L1]
    l2 = const[K_L2]
    d = const[K_D]
    dt = const[K_DT]
    encoder_update(qpos[7:19], const[K_ENC_RES], const[K_VEL_ALPHA], 1.0 / dt, enc_state, q_enc, qd_filt)
    p = np.empty(3)
    jac = np.empty((3, 3))
    f = np.empty(3)
    for leg in range(4):
        b = 3 * leg
        leg_fk_jacobian(
            q_enc[b], q_enc[b + 1], q_enc[b + 2], hips[leg, 0], hips[leg, 1], sides[leg], d, l1, l2, p, jac
        )
        for a in range(3):
            v = jac[a, 0] * qd_filt[b] + jac[a, 1] * qd_filt[b + 1] + jac[a, 2] * qd_filt[b + 2]
            f[a] = (
                cmd[2, leg, a] * (cmd[0, leg, a] - p[a])
                + cmd[3, leg, a] * (cmd[1, leg, a] - v)
                + cmd[4, leg, a]
            )
        for k in range(3):
            j = b + k
            tau = jac[0, k] * f[0] + jac[1, k] * f[1] + jac[2, k] * f[2]
            tau += cmd[7, leg, k] * (cmd[5, leg, k] - q_enc[j]) + cmd[8, leg, k] * (
                cmd[6, leg, k] - qd_filt[j]
            )
            tau += cmd[9, leg, k] + cmd[10, leg, k]
            # Torque–speed envelope: full torque when braking; in the motoring quadrant a
            # voltage line from the corner speed down to zero torque at the max speed.
            w = qvel[6 + j]
            lim = tau_max[k]
            if tau * w > 0.0:
                aw = abs(w)
                if aw > w_corner[k]:
                    lim = tau_max[k] * max(0.0, (w_max[k] - aw) / (w_max[k] - w_corner[k]))
            if tau > lim:
                tau = lim
            elif tau < -lim:
                tau = -lim
            ctrl_out[j] = tau
    # Electrical power of the actual actuator torques (copper loss + mechanical).
    bus = bus_power(act_torque, qvel[6:18], gears, const[K_KT], const[K_RES])
    energy[0] += bus * dt
    energy[1] = bus


@njit(cache=True)
def bus_power(joint_torque, joint_speed, gears, torque_per_amp, loss_resistance):
    """Battery power of the twelve motors, W (module docstring): Σ (R_loss i_q² + τ ω) with
    i_q = τ / (torque_per_amp · N), clipped at zero. ``gears``: (3,) per joint kind."""
    bus = 0.0
    for j in range(12):
        tq = joint_torque[j]
        cur = tq / (torque_per_amp * gears[j % 3])
        bus += cur * cur * loss_resistance + tq * joint_speed[j]
    if bus < 0.0:
        bus = 0.0
    return bus


def motor_power_terms(params, joint_torque, joint_speed) -> tuple[np.ndarray, np.ndarray]:
    """Per joint (12,): copper loss and mechanical power, W, of joint torques (N·m) at joint
    speeds (rad/s), legs FR, FL, HR, HL × (abad, hip, knee). Their sum, clipped at zero, is
    :func:`bus_power`; the split is for reports."""
    tau = np.asarray(joint_torque, dtype=float).reshape(12)
    w = np.asarray(joint_speed, dtype=float).reshape(12)
    cur = tau / (params.motor_torque_per_amp * np.tile(params.joint_gear_ratios, 4))
    return params.motor_loss_resistance * cur**2, tau * w
