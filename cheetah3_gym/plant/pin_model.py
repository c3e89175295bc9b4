"""Pinocchio model of the Cheetah 3, built from the same ``Cheetah3Params`` as the MuJoCo
model (``cheetah3_gym.plant.models``). Kept apart so that the controllers can use Pinocchio
without importing MuJoCo."""

from __future__ import annotations

import numpy as np

from cheetah3_gym.plant.params import LEG_NAMES, Cheetah3Params, leg_link_frames


def pinocchio_model(params: Cheetah3Params | None = None, *, fixed_base: bool = False):
    """Floating-base ``pinocchio.Model`` of the same robot (joints in MuJoCo's order).

    With ``fixed_base=True`` the trunk is the world frame and only the twelve leg joints
    remain (the leg dynamics of paper eq. 7, expressed in the body frame).

    The free-flyer configuration is (x, y, z, qx, qy, qz, qw) – Pinocchio's quaternion
    order – followed by the 12 joint angles; velocities are (v_body, ω_body, q̇). Rotor
    inertia is carried in ``model.armature`` as in the MuJoCo model. Each foot has a frame
    ``{leg}_foot``.
    """
    import pinocchio as pin

    p = params or Cheetah3Params()
    model = pin.Model()
    model.name = "cheetah3"
    if fixed_base:
        root = 0
    else:
        root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
        model.appendBodyToJoint(
            root, pin.Inertia(p.trunk_mass, np.zeros(3), np.diag(p.body_inertia)), pin.SE3.Identity()
        )
    model.addFrame(pin.Frame("trunk", root, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    model.addFrame(pin.Frame("imu", root, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    armature = p.joint_armature
    arm = []
    for leg, name in enumerate(LEG_NAMES):
        f = leg_link_frames(p, leg)
        j_abad = model.addJoint(root, pin.JointModelRX(), pin.SE3(np.eye(3), f["abad_pos"]), f"{name}_abad")
        model.appendBodyToJoint(
            j_abad,
            pin.Inertia(p.abad_link_mass, f["abad_com"], np.diag(p.abad_link_inertia)),
            pin.SE3.Identity(),
        )
        j_hip = model.addJoint(j_abad, pin.JointModelRY(), pin.SE3(np.eye(3), f["thigh_pos"]), f"{name}_hip")
        model.appendBodyToJoint(
            j_hip, pin.Inertia(p.thigh_mass, f["thigh_com"], np.diag(p.thigh_inertia)), pin.SE3.Identity()
        )
        j_knee = model.addJoint(j_hip, pin.JointModelRY(), pin.SE3(np.eye(3), f["shank_pos"]), f"{name}_knee")
        model.appendBodyToJoint(
            j_knee, pin.Inertia(p.shank_mass, f["shank_com"], np.diag(p.shank_inertia)), pin.SE3.Identity()
        )
        model.addFrame(
            pin.Frame(f"{name}_foot", j_knee, 0, pin.SE3(np.eye(3), f["foot_pos"]), pin.FrameType.OP_FRAME)
        )
        arm.extend(armature.tolist())
        lo = [p.abad_range[0], -1e3 if p.hip_range is None else p.hip_range[0], p.knee_range[0]]
        hi = [p.abad_range[1], 1e3 if p.hip_range is None else p.hip_range[1], p.knee_range[1]]
        iq = model.joints[j_abad].idx_q
        model.lowerPositionLimit[iq : iq + 3] = lo
        model.upperPositionLimit[iq : iq + 3] = hi
        model.effortLimit[model.joints[j_abad].idx_v : model.joints[j_abad].idx_v + 3] = p.joint_max_torque
        model.velocityLimit[model.joints[j_abad].idx_v : model.joints[j_abad].idx_v + 3] = p.joint_max_speed
    model.armature = np.concatenate([np.zeros(0 if fixed_base else 6), np.array(arm)])
    model.gravity = pin.Motion(np.array([0, 0, -9.81]), np.zeros(3))
    return model
