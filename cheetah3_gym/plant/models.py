"""MuJoCo and Pinocchio models of the Cheetah 3, both built from one ``Cheetah3Params``.

The MuJoCo model is built with ``mujoco.MjSpec`` (no hand-written XML), the Pinocchio
model with its Python API; ``tests/plant/test_models.py`` holds the two equal (mass, foot
positions, foot Jacobians, joint-space mass matrix).

Names: legs ``FR, FL, HR, HL``; joints and actuators ``{leg}_abad``, ``{leg}_hip``,
``{leg}_knee``; bodies ``trunk``, ``{leg}_abad_link``, ``{leg}_thigh``, ``{leg}_shank``;
sites ``{leg}_foot`` (centre of the foot sphere) and ``imu`` (trunk origin).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from cheetah3_gym.plant.params import JOINT_KINDS, LEG_NAMES, Cheetah3Params, leg_link_frames

#: Collision groups: the robot collides with the world, never with itself.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 2

PHYSICS_TIMESTEP = 1.0 / 4500.0

_RGBA_TRUNK = [0.55, 0.57, 0.6, 1.0]
_RGBA_LINK = [0.85, 0.3, 0.15, 1.0]
_RGBA_FOOT = [0.1, 0.1, 0.1, 1.0]


def _add_link(parent, name: str, pos, mass: float, com, inertia):
    """A child body with explicit mass, centre of mass and diagonal inertia."""
    body = parent.add_body(name=name, pos=np.asarray(pos).tolist())
    body.explicitinertial = True
    body.mass = mass
    body.ipos = np.asarray(com).tolist()
    body.inertia = list(inertia)
    return body


def _add_hinge(body, name: str, axis, armature: float, p: Cheetah3Params, limits) -> None:
    """A leg joint with the drive's reflected rotor inertia and gear friction and damping;
    ``limits`` (low, high) rad, or None for a continuous joint."""
    kw = {} if limits is None else dict(range=list(limits), limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    body.add_joint(
        name=name,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=axis,
        armature=armature,
        damping=p.joint_damping,
        frictionloss=p.joint_friction,
        **kw,
    )


def robot_spec(
    params: Cheetah3Params | None = None,
    *,
    floor: bool = True,
    timestep: float = PHYSICS_TIMESTEP,
    terrain: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjSpec:
    """The robot as an editable ``mujoco.MjSpec`` (tasks add terrain before compiling)."""
    p = params or Cheetah3Params()
    spec = mujoco.MjSpec()
    spec.modelname = "cheetah3"
    spec.compiler.degree = False  # MJCF defaults to degrees: our ranges are radians.
    spec.compiler.autolimits = True
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    friction = [p.ground_friction, 0.005, 0.0001]
    solref = list(p.contact_solref)

    world = spec.worldbody
    # Renders: a checker floor (so that motion shows) and a gradient sky.
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.78, 0.8, 0.84],
        rgb2=[0.62, 0.65, 0.7],
        width=256,
        height=256,
    )
    spec.add_material(name="grid", textures=["", "grid"], texrepeat=[1, 1], texuniform=True, reflectance=0.05)
    spec.add_texture(
        name="skybox",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.95, 0.97, 1.0],
        width=256,
        height=256,
    )
    if floor:
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            friction=friction,
            solref=solref,
            contype=WORLD_CONTYPE,
            conaffinity=WORLD_CONAFFINITY,
            material="grid",
        )
    world.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)

    trunk = world.add_body(name="trunk", pos=[0, 0, 0.45])
    trunk.add_freejoint(name="root")
    trunk.explicitinertial = True
    trunk.mass = p.trunk_mass
    trunk.inertia = list(p.body_inertia)
    trunk.ipos = [0, 0, 0]
    trunk.add_geom(
        name="trunk",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[p.body_length / 2, p.body_width / 2, p.body_height / 2],
        rgba=_RGBA_TRUNK,
        contype=ROBOT_CONTYPE,
        conaffinity=ROBOT_CONAFFINITY,
        friction=friction,
        solref=solref,
        mass=0.0,
        density=0.0,
    )
    trunk.add_site(name="imu", pos=[0, 0, 0], size=[0.01, 0.01, 0.01])
    trunk.add_site(name="rope_attach", pos=[0, 0, p.body_height / 2], size=[0.01, 0.01, 0.01])
    trunk.add_camera(
        name="tracking",
        pos=[0.0, -2.6, 0.6],
        xyaxes=[1, 0, 0, 0, 0.25, 1],
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
    )

    max_torque = p.joint_max_torque
    armature = p.joint_armature
    tau_lag = p.current_loop_time_constant
    for leg, name in enumerate(LEG_NAMES):
        f = leg_link_frames(p, leg)
        abad = _add_link(
            trunk, f"{name}_abad_link", f["abad_pos"], p.abad_link_mass, f["abad_com"], p.abad_link_inertia
        )
        _add_hinge(abad, f"{name}_abad", [1, 0, 0], armature[0], p, p.abad_range)
        abad.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.055, 0.04, 0],
            pos=f["thigh_pos"].tolist(),
            quat=[0.7071068, 0.7071068, 0, 0],
            rgba=_RGBA_TRUNK,
            contype=0,
            conaffinity=0,
            mass=0.0,
            density=0.0,
        )

        thigh = _add_link(
            abad, f"{name}_thigh", f["thigh_pos"], p.thigh_mass, f["thigh_com"], p.thigh_inertia
        )
        _add_hinge(thigh, f"{name}_hip", [0, 1, 0], armature[1], p, p.hip_range)
        thigh.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.025, 0, 0],
            fromto=[0, 0, 0, 0, 0, -p.thigh_length],
            rgba=_RGBA_LINK,
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            friction=friction,
            solref=solref,
            mass=0.0,
            density=0.0,
        )

        shank = _add_link(
            thigh, f"{name}_shank", f["shank_pos"], p.shank_mass, f["shank_com"], p.shank_inertia
        )
        _add_hinge(shank, f"{name}_knee", [0, 1, 0], armature[2], p, p.knee_range)
        shank.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.016, 0, 0],
            fromto=[0, 0, 0, 0, 0, -p.shank_length + p.foot_radius],
            rgba=_RGBA_LINK,
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            friction=friction,
            solref=solref,
            mass=0.0,
            density=0.0,
        )
        shank.add_geom(
            name=f"{name}_foot",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[p.foot_radius, 0, 0],
            pos=f["foot_pos"].tolist(),
            rgba=_RGBA_FOOT,
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            friction=friction,
            solref=solref,
            condim=3,
            mass=0.0,
            density=0.0,
        )
        shank.add_site(name=f"{name}_foot", pos=f["foot_pos"].tolist(), size=[0.005, 0.005, 0.005])

    # Actuators: joint torque motors behind the current loop (400 Hz first-order lag,
    # MuJoCo's exact filter), limited to the peak joint torque.
    for name in LEG_NAMES:
        for k, kind in enumerate(JOINT_KINDS):
            act = spec.add_actuator(
                name=f"{name}_{kind}", target=f"{name}_{kind}", trntype=mujoco.mjtTrn.mjTRN_JOINT
            )
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            act.dynprm[0] = tau_lag
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.gainprm[0] = 1.0
            act.biastype = mujoco.mjtBias.mjBIAS_NONE
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-max_torque[k], max_torque[k]]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            # Randomised torque gains up to +10 % must not be clipped away.
            act.forcerange = [-1.25 * max_torque[k], 1.25 * max_torque[k]]

    spec.add_sensor(
        name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu"
    )
    spec.add_sensor(
        name="imu_accel",
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="imu",
    )
    if terrain is not None:
        terrain(spec)
    return spec


def mujoco_model(
    params: Cheetah3Params | None = None,
    *,
    floor: bool = True,
    timestep: float = PHYSICS_TIMESTEP,
    terrain: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjModel:
    """Compiled MuJoCo model of the robot on flat ground (``floor=True``).

    ``terrain`` is called with the ``MjSpec`` before compiling, to add stairs, belts, ropes.
    """
    return robot_spec(params, floor=floor, timestep=timestep, terrain=terrain).compile()


def pinocchio_model(params: Cheetah3Params | None = None, *, fixed_base: bool = False):
    """See :func:`cheetah3_gym.plant.pin_model.pinocchio_model` (kept here for discoverability)."""
    from cheetah3_gym.plant.pin_model import pinocchio_model as build

    return build(params, fixed_base=fixed_base)
