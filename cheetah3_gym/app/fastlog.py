"""A tick's six 1 kHz channels written as LCM event-log records by one compiled call.

``bus.ChannelRecorder`` gathers the tick's arrays (the sensor reading, the leg command,
the estimate, the simulator's state and contacts, the gait state, the motors'
constants) and :func:`encode_tick` writes the records of ``leg_control_data``,
``leg_control_command``, ``state_estimator``, ``ground_truth``, ``gait_state`` and
``motor_power``, byte for byte what the generated classes' ``encode()`` gives (a test
decodes and re-encodes every channel of a log), straight into the log's buffer
(``bus.LogWriter.tail``) or into one that ``bus.split_records`` cuts into events. The feet's
contact forces are computed in the kernel as ``mj_contactForce`` does (the same bits: a
log written with ``mj_contactForce`` replays bit-identical), so no Python loop over the
contacts is left.
An LCM event record is ``sync 0xEDA1DA01 (u32), event number (i64), utime (i64), channel
length (i32), data length (i32), channel, data``, big-endian.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.plant.kinematics import all_legs_fk_jacobian

SYNC = 0xEDA1DA01
#: The six tick channels, in the order encode_tick writes them.
TICK_CHANNELS = (
    "leg_control_data",
    "leg_control_command",
    "state_estimator",
    "ground_truth",
    "gait_state",
    "motor_power",
)
#: LegCommand rows (records.COMMAND_FIELDS) of leg_control_command's fields after tau_ff.
COMMAND_ROWS = np.array([4, 5, 6, 0, 1, 2, 3, 7, 8])


@njit(cache=True, inline="always")
def _u32(out, p, x):
    out[p] = (x >> 24) & 0xFF
    out[p + 1] = (x >> 16) & 0xFF
    out[p + 2] = (x >> 8) & 0xFF
    out[p + 3] = x & 0xFF
    return p + 4


@njit(cache=True, inline="always")
def _u64(out, p, x):
    for k in range(8):
        out[p + k] = (x >> (56 - 8 * k)) & 0xFF
    return p + 8


@njit(cache=True)
def _f4s(out, p, values, s4, u4):
    for i in range(values.size):
        s4[0] = values.flat[i]
        p = _u32(out, p, np.int64(u4[0]))
    return p


@njit(cache=True)
def _f8s(out, p, values, s8, u8):
    for i in range(values.size):
        s8[0] = values.flat[i]
        p = _u64(out, p, np.uint64(u8[0]))
    return p


@njit(cache=True)
def _f8(out, p, x, s8, u8):
    s8[0] = x
    return _u64(out, p, np.uint64(u8[0]))


@njit(cache=True)
def _bools(out, p, values):
    for i in range(values.size):
        out[p + i] = 1 if values[i] else 0
    return p + values.size


@njit(cache=True)
def _string(out, p, text):
    p = _u32(out, p, np.int64(text.size + 1))
    for i in range(text.size):
        out[p + i] = text[i]
    out[p + text.size] = 0
    return p + text.size + 1


@njit(cache=True)
def _record_start(out, p, eventnum, utime, names, name_off, c, fps):
    """The record header and the fingerprint of channel ``c``; returns (position of the data
    length, start of the data, position after the fingerprint)."""
    p = _u32(out, p, np.int64(SYNC))
    p = _u64(out, p, np.uint64(eventnum))
    p = _u64(out, p, np.uint64(utime))
    n = name_off[c + 1] - name_off[c]
    p = _u32(out, p, np.int64(n))
    at_len = p
    p += 4
    for i in range(n):
        out[p + i] = names[name_off[c] + i]
    p += n
    start = p
    for i in range(8):
        out[p + i] = fps[c, i]
    return at_len, start, p + 8


@njit(cache=True)
def encode_tick(
    out, eventnum, utime, channels, scratch, model, reading, cmd, estimate, truth, contacts, gait
):
    """Write the six records of one tick into ``out`` from byte 0, numbered from
    ``eventnum`` at ``utime`` (µs); returns the bytes written. The rest are plain tuples
    (numba's dispatcher types them in C), unpacked by name below:

    * ``channels`` = (names (uint8, the six names joined), name_off (7,) their offsets,
      fps (6, 8) their packed fingerprints, rows: ``COMMAND_ROWS``), built once;
    * ``scratch`` = float64 (4, 3) foot positions, (4, 3, 3) Jacobians, (3, 3) rotation,
      (4, 3) foot forces, preallocated;
    * ``model`` = (hips (4, 2), sides (4,), geom (d, l1, l2) of the legs, leg_of_geom
      (ngeom,) the leg of each geom (-1: not a foot), kt_gear (12,) 1.5 K_t N, loss_r
      1.5 R, pyramidal: the model's friction cone), built once;
    * ``reading`` = (q, qd, tau) of the sensor reading; ``cmd`` the packed LegCommand;
    * ``estimate`` = (position, velocity, rotation, rpy, omega_body, omega_world,
      quaternion) of the state estimate;
    * ``truth`` = (qpos, qvel, actuator_force, battery_w, energy_j): the simulator's state
      and the motors' power and energy;
    * ``contacts`` = the contacts' ``geom`` (ncon, 2), ``frame`` (ncon, 9),
      ``efc_address``, ``dim``, ``friction`` and MjData's ``efc_force``: the feet's forces
      in the world frame (the contact-frame force as ``mj_contactForce`` computes it,
      :func:`_contact_force`), the force on geom2 along +normal;
    * ``gait`` = (gait name (uint8), command (3,), phase, scheduled and control contacts,
      contact probability (4,), counters (3,): early, late touchdowns, steps detected,
      force source (uint8)).
    """
    names, name_off, fps, rows = channels
    p_foot, jac, R, foot_force = scratch
    hips, sides, geom, leg_of_geom, kt_gear, loss_r, pyramidal = model
    q, qd, tau_reading = reading
    est_p, est_v, est_rot, est_rpy, est_wb, est_ww, est_quat = estimate
    qpos, qvel, tau_true, battery_w, energy_j = truth
    contact_geoms, contact_frames, contact_efc, contact_dims, contact_friction, efc_force = contacts
    gait_name, command, phase, sched, ctrl, prob, counters, force_source = gait
    s4 = np.empty(1, dtype=np.float32)
    u4 = s4.view(np.uint32)
    s8 = np.empty(1, dtype=np.float64)
    u8 = s8.view(np.uint64)
    foot_contact = np.zeros(4, dtype=np.bool_)
    foot_force[:] = 0.0
    cf = np.zeros(6)
    for i in range(contact_geoms.shape[0]):
        legs = (leg_of_geom[contact_geoms[i, 0]], leg_of_geom[contact_geoms[i, 1]])
        if legs[0] < 0 and legs[1] < 0:
            continue
        _contact_force(efc_force, contact_efc[i], contact_dims[i], contact_friction[i], pyramidal, cf)
        for side in range(2):
            leg = legs[side]
            if leg < 0:
                continue
            sign = -1.0 if side == 0 else 1.0
            foot_contact[leg] = True
            for a in range(3):
                # frame rows are the contact axes: world force = frameᵀ f
                f = (
                    contact_frames[i, a] * cf[0]
                    + contact_frames[i, 3 + a] * cf[1]
                    + contact_frames[i, 6 + a] * cf[2]
                )
                foot_force[leg, a] += sign * f
    p = 0
    # leg_control_data: q qd p v tau_est (float)
    at_len, start, p = _record_start(out, p, eventnum, utime, names, name_off, 0, fps)
    all_legs_fk_jacobian(q, hips, sides, geom[0], geom[1], geom[2], p_foot, jac)
    p = _f4s(out, p, q, s4, u4)
    p = _f4s(out, p, qd, s4, u4)
    p = _f4s(out, p, p_foot, s4, u4)
    for leg in range(4):
        for a in range(3):
            v = 0.0
            for j in range(3):
                v += jac[leg, a, j] * qd[3 * leg + j]
            s4[0] = v
            p = _u32(out, p, np.int64(u4[0]))
    p = _f4s(out, p, tau_reading, s4, u4)
    _u32(out, at_len, np.int64(p - start))
    # leg_control_command: tau_ff (+ residual) then the rows (float)
    at_len, start, p = _record_start(out, p, eventnum + 1, utime, names, name_off, 1, fps)
    for leg in range(4):
        for a in range(3):
            s4[0] = cmd[9, leg, a] + cmd[10, leg, a]
            p = _u32(out, p, np.int64(u4[0]))
    for r in rows:
        p = _f4s(out, p, cmd[r], s4, u4)
    _u32(out, at_len, np.int64(p - start))
    # state_estimator: p vWorld vBody rpy omegaBody omegaWorld quat (float)
    at_len, start, p = _record_start(out, p, eventnum + 2, utime, names, name_off, 2, fps)
    p = _f4s(out, p, est_p, s4, u4)
    p = _f4s(out, p, est_v, s4, u4)
    for a in range(3):
        s4[0] = est_v[0] * est_rot[0, a] + est_v[1] * est_rot[1, a] + est_v[2] * est_rot[2, a]
        p = _u32(out, p, np.int64(u4[0]))
    p = _f4s(out, p, est_rpy, s4, u4)
    p = _f4s(out, p, est_wb, s4, u4)
    p = _f4s(out, p, est_ww, s4, u4)
    p = _f4s(out, p, est_quat, s4, u4)
    _u32(out, at_len, np.int64(p - start))
    # ground_truth (double; contact boolean)
    at_len, start, p = _record_start(out, p, eventnum + 3, utime, names, name_off, 3, fps)
    p = _f8s(out, p, qpos[0:7], s8, u8)
    _quat_to_rot(qpos[3:7], R)
    p = _f8(out, p, math.atan2(R[2, 1], R[2, 2]), s8, u8)
    p = _f8(out, p, math.asin(max(-1.0, min(1.0, -R[2, 0]))), s8, u8)
    p = _f8(out, p, math.atan2(R[1, 0], R[0, 0]), s8, u8)
    p = _f8s(out, p, qvel[0:6], s8, u8)
    p = _f8s(out, p, qpos[7:19], s8, u8)
    p = _f8s(out, p, qvel[6:18], s8, u8)
    p = _f8s(out, p, tau_true, s8, u8)
    all_legs_fk_jacobian(qpos[7:19], hips, sides, geom[0], geom[1], geom[2], p_foot, jac)
    for leg in range(4):
        for a in range(3):
            # (foot_body @ R.T)[leg, a] + p[a], summed as numpy's matmul does for 3 terms
            x = p_foot[leg, 0] * R[a, 0] + p_foot[leg, 1] * R[a, 1] + p_foot[leg, 2] * R[a, 2]
            p = _f8(out, p, x + qpos[a], s8, u8)
    p = _f8s(out, p, foot_force, s8, u8)
    p = _bools(out, p, foot_contact)
    _u32(out, at_len, np.int64(p - start))
    # gait_state
    at_len, start, p = _record_start(out, p, eventnum + 4, utime, names, name_off, 4, fps)
    p = _string(out, p, gait_name)
    p = _f8s(out, p, command, s8, u8)
    p = _f8s(out, p, phase, s8, u8)
    p = _bools(out, p, sched)
    p = _bools(out, p, ctrl)
    p = _f8s(out, p, prob, s8, u8)
    for k in range(3):
        p = _u32(out, p, np.int64(counters[k]) & 0xFFFFFFFF)
    p = _string(out, p, force_source)
    _u32(out, at_len, np.int64(p - start))
    # motor_power: copper_w mechanical_w battery_w energy_j (double)
    at_len, start, p = _record_start(out, p, eventnum + 5, utime, names, name_off, 5, fps)
    for j in range(12):
        cur = tau_true[j] / kt_gear[j]
        p = _f8(out, p, cur * cur * loss_r, s8, u8)
    for j in range(12):
        p = _f8(out, p, tau_true[j] * qvel[6 + j], s8, u8)
    p = _f8(out, p, battery_w, s8, u8)
    p = _f8(out, p, energy_j, s8, u8)
    _u32(out, at_len, np.int64(p - start))
    return p


@njit(cache=True)
def _contact_force(efc_force, adr, dim, friction, pyramidal, result):
    """MuJoCo's ``mj_contactForce`` of one contact (contact frame, 6 numbers): its rows of
    ``efc_force`` as they are (elliptic cones) or decoded from the pyramid
    (``mju_decodePyramid``: normal = the sum of the edges' forces, tangent i = (edge 2i -
    edge 2i+1) × friction i), in MuJoCo's order of operations, so the same bits."""
    result[:] = 0.0
    if adr < 0:
        return
    if not pyramidal or dim == 1:
        for k in range(dim):
            result[k] = efc_force[adr + k]
        return
    s = 0.0
    for k in range(2 * (dim - 1)):
        s += efc_force[adr + k]
    result[0] = s
    for k in range(dim - 1):
        result[k + 1] = (efc_force[adr + 2 * k] - efc_force[adr + 2 * k + 1]) * friction[k]


@njit(cache=True)
def _quat_to_rot(q, R):
    """MuJoCo's mju_quat2Mat (the quaternion normalised as MuJoCo does not: unit input)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = w * w + x * x - y * y - z * z
    R[1, 1] = w * w - x * x + y * y - z * z
    R[2, 2] = w * w - x * x - y * y + z * z
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
