"""The one robot description: every physical number of the MIT Cheetah 3.

``Cheetah3Params()`` is the paper's robot (Bledt et al., IROS 2018, Tables I and II,
Sec. II). Numbers the paper leaves open come from ``shared/REFERENCE.md`` (the MIT
Cheetah-Software model and actuator model); each such choice is documented beside
the number.

Conventions used throughout the project (written down once, here):

* World frame: z up. Body (trunk) frame: x forward, y left, z up.
* Quaternions are MuJoCo's (w, x, y, z).
* Legs are ordered ``FR, FL, HR, HL`` (index 0..3). ``side_sign`` is -1 for right legs
  and +1 for left legs.
* Each leg has three joints: ``abad`` (about body x), ``hip`` (about the ab/ad link's y),
  ``knee`` (about the thigh's y). With all joints at zero the leg hangs straight down.
  A positive hip angle swings the thigh backwards (foot towards -x); for a given hip
  angle a positive knee angle swings the shank backwards too.
* Knees "forward" means the knee joint sits ahead of the hip-foot line (knee angle > 0,
  hip angle < 0 in a crouch), "backward" behind it (knee angle < 0, hip angle > 0).
* Foot kinematics refer to the centre of the foot sphere (the ``{leg}_foot`` site). On
  flat ground the contact point lies ``foot_radius`` below it.
* Forces on feet are ground reaction forces: exerted by the ground on the robot, in N.

Stance posture (used by the controllers' nominal height and ``nominal_joint_angles``): the
trunk 0.45 m above the ground with each foot straight below its hip, knees forward: the MIT
code's Cheetah 3 body height (``_body_height = 0.45`` in its convex-MPC locomotion). The
hip-to-ground distance is then 66 % of l1 + l2 (the foot centre at 63 %), near the "70 %
extension, a typical configuration during operation" of Sec. II-B; the knee bends 101.6°.
Derived: with the foot under the hip the hip's moment arm is zero and the knee carries each
leg's 110 N alone, 110 N · l1 · 0.775 = 29.1 N·m at the joint, 3.30 N·m at the motor, so
standing costs 4 × 46 W = 184 W of copper loss (power model below); at 70 % extension it
would be 156 W (knee torque ∝ √(1 − e²)).

The stance height is the largest term in the trot's cost of transport. The paper does not
state the height of its treadmill runs, so 0.45 m stays (the tasks' trot must not move), and
``cheetah3 reproduce`` sweeps it with the same motion model and power model, only
``LocomotionConfig.height`` changed: the MPC trot's CoT at 1.5 / 2.0 m/s is 0.71 / 1.16 at
0.45 m, 0.62 / 0.73 at 0.50 m, 0.53 / 0.51 at 0.55 m and 0.47 / 0.45 at 0.58 m (85 %
extension), the paper's lowest trot CoT 0.45 (``benchmarks/reproduce/report.md``, "Stance
height").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

LEG_NAMES: tuple[str, ...] = ("FR", "FL", "HR", "HL")
JOINT_KINDS: tuple[str, ...] = ("abad", "hip", "knee")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEG_NAMES for kind in JOINT_KINDS)
#: +1 for front legs, -1 for hind legs.
FRONT_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
#: -1 for right legs, +1 for left legs.
SIDE_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])
GRAVITY = 9.81


@dataclass(frozen=True)
class Cheetah3Params:
    """Physical parameters of the MIT Cheetah 3 (paper Tables I, II; Sec. II).

    All lengths in m, masses in kg, inertias in kg·m² (about the body's centre of mass, in
    the body's frame), angles in rad, torques in N·m, speeds in rad/s.
    """

    # --- Trunk (paper Table I) -------------------------------------------------------
    total_mass: float = 45.0
    """Total robot mass, Table I. The trunk mass is whatever the legs leave of it."""
    body_inertia: tuple[float, float, float] = (0.35, 2.1, 2.1)
    """Table I body inertia Ixx, Iyy, Izz. Used as the trunk's inertia in the plant and as
    the centroidal inertia I_G in the controllers' model (eq. 1)."""
    body_length: float = 0.600
    body_width: float = 0.256
    body_height: float = 0.200

    # --- Leg geometry -----------------------------------------------------------------
    hip_x: float = 0.300
    """Ab/ad axis position along x, MIT code: (±0.300, ±0.128, 0)."""
    hip_y: float = 0.128
    abad_offset: float = 0.045
    """Lateral offset ab/ad axis → hip axis (MIT code), signed by the side."""
    thigh_length: float = 0.34
    """l1, Table I (MIT code 0.342; the paper's number is kept)."""
    shank_length: float = 0.34
    """l2, Table I, knee axis to the foot's centre."""
    foot_radius: float = 0.02
    """Foot sphere radius. The paper gives a 10 mm 60A urethane cover and no radius; 20 mm
    (a 10 mm core plus the 10 mm cover) is our choice. The ``{leg}_foot`` site sits at the
    sphere's centre, the end of the shank; on flat ground the contact point is
    ``foot_radius`` below it."""

    # --- Masses (Table I total 45 kg; Sec. II-B: links 2.7 kg for four legs) ---------------
    abad_link_mass: float = 1.645
    """Ab/ad link, carrying the co-axial hip and knee actuators (MIT identified value)."""
    thigh_mass: float = 0.366
    """Thigh: 2.7 kg / 4 legs split 54:46 thigh:shank as in the MIT identified masses."""
    shank_mass: float = 0.309
    abad_link_inertia: tuple[float, float, float] = (2.1e-3, 2.5e-3, 2.1e-3)
    """Ab/ad link about its COM: a solid cylinder (r = 55 mm, 80 mm long, axis y) for the
    co-axial hip and knee actuators it carries. The MIT identified value (1.3e-4, 2.4e-4,
    1.1e-4) is too small for 1.6 kg of motors and sits on the triangle-inequality edge; the
    rotors' spin inertia is carried separately as reflected armature (``rotor_inertia``)."""
    thigh_inertia: tuple[float, float, float] = (3.6e-3, 3.6e-3, 1.0e-4)
    """Thigh about its COM: the MIT values (for a 1.071 kg thigh) scaled by the mass ratio
    0.366/1.071, so that the Paper's 2.7 kg of links holds."""
    shank_inertia: tuple[float, float, float] = (3.0e-3, 3.0e-3, 6.0e-5)
    """Shank about its COM, scaled from the MIT values the same way (0.309/0.902)."""
    thigh_com_fraction: float = 0.4
    """Thigh COM as a fraction of l1 from the hip axis (mass sits near the hip)."""
    shank_com_fraction: float = 0.4
    """Shank COM as a fraction of l2 from the knee axis."""
    abad_link_com: float = 0.04
    """Ab/ad link COM, lateral distance from the ab/ad axis (towards the hip actuators)."""

    # --- Actuators (Table II, Sec. II-B) -------------------------------------------------
    gear_ratio: float = 7.67
    knee_chain_ratio: float = 1.15
    actuator_max_torque: float = 230.0
    """Table II, at the actuator (planetary) output. The knee joint gets ×1.15."""
    actuator_max_speed: float = 21.0
    """Table II, at the actuator output. The knee joint gets ÷1.15."""
    corner_speed_fraction: float = 0.5
    """Torque–speed envelope (our choice; the paper gives only the two limits): full torque
    in the motoring quadrant up to this fraction of the max speed, then a straight voltage
    line to zero torque at the max speed. Braking (torque against the motion) keeps full
    torque. The MIT code's 65 V / Kt model would reach only ~16 rad/s: Table II wins."""
    rotor_inertia: float = 4.0e-4
    """Rotor inertia about its axis (not in the paper; estimated for a ~0.5 kg rotor of
    ~40 mm gyration radius). Reflected to the joint as armature = I_r · N²."""
    current_loop_bandwidth_hz: float = 400.0
    """Sec. II-C: 20 kHz current control with 400 Hz closed-loop bandwidth, modelled as a
    first-order lag with time constant 1 / (2π · 400) s."""
    joint_damping: float = 0.1
    """Viscous gear damping, N·m·s/rad at the joint (MIT ActuatorModel)."""
    joint_friction: float = 1.0
    """Dry gear friction, N·m at the joint (MIT ActuatorModel)."""
    torque_error: float = 0.10
    """Static torque error bound (Sec. II-B: about ±10 %). Used by randomisation only."""
    motor_kt: float = 0.266
    """Motor constant K_t, N·m/A (MIT ActuatorModel), in that model's convention: the
    per-phase constant (flux linkage × pole pairs), so that the motor torque is
    τ_m = 1.5 K_t i_q, with i_q the q-axis current of the amplitude-invariant dq transform
    (the peak phase current). The MIT code writes ``iDes = tauDesMotor / (_kt * 1.5)`` and
    ``tau = 1.5 * _kt * (v - bemf) / _R``; the MIT motor-drive firmware states the same
    constant as "KT = WB·NPP·3/2, N·m per peak phase amp". The factor 1.5 is
    ``motor_torque_current_factor``; ``motor_torque_per_amp`` = 1.5 K_t = 0.399 N·m/A."""
    motor_torque_current_factor: float = 1.5
    """τ_m = factor · K_t · i_q (see ``motor_kt``): 3/2 of the amplitude-invariant dq
    transform (MIT ActuatorModel)."""
    motor_resistance: float = 0.45
    """Winding resistance per phase, Ω (MIT ActuatorModel: the R of its q-axis voltage
    equation v_q = R i_q + e, which is the phase resistance in the amplitude-invariant dq
    frame). Check (derived): at the Table II stall torque, 230 N·m / 7.67 = 30.0 N·m at the
    motor, i_q = 30.0 / 0.399 = 75 A needs v_q = R i_q = 34 V, within the 65 V bus's
    sinusoidal limit 65 / √3 = 37.5 V; reading K_t as torque per amp (i = τ / K_t, 113 A)
    would need 51 V, so the 230 N·m of Table II could not be reached at stall."""
    copper_loss_factor: float = 1.5
    """Copper loss of the three phase windings at peak phase current i_q: 3 · R (i_q/√2)²
    = 1.5 R i_q² (= 3/2 R (i_d² + i_q²) with i_d = 0, as the drives command). Together:
    P_cu = 1.5 R (τ_m / (1.5 K_t))² = R τ_m² / (1.5 K_t²) per motor, 2/3 of the
    i = τ / K_t, P = i² R reading (``motor_loss_resistance`` = 1.5 R = 0.675 Ω)."""
    battery_voltage: float = 65.0
    """Bus voltage, V (MIT ActuatorModel). Used only in the derivations above: the drives
    are modelled lossless (battery power = the motors' electrical power, ``actuators``), and
    the speed envelope is Table II's (``corner_speed_fraction``)."""
    computer_power: float = 85.0
    """W drawn by the locomotion computer, excluded from CoT (Sec. IV-A: "power consumption
    was logged by measuring battery current, and does not include ... the computer").
    The simulated battery power is what the twelve motors draw: copper loss plus mechanical
    power, with braking motors feeding the others on the shared bus and nothing charged back
    into the battery (``cheetah3_gym.plant.actuators``). Not modelled, because the paper gives no
    number for them: drive switching and conduction losses and the leg controllers' own
    electronics, which the hardware's battery current includes."""

    # --- Joint ranges (Sec. II-A, II-B) ----------------------------------------------------
    abad_range: tuple[float, float] = (-math.radians(50.0), math.radians(50.0))
    """"More than ±45°": ±50° chosen."""
    hip_range: tuple[float, float] | None = None
    """Continuous (Sec. II-B): unlimited."""
    knee_range: tuple[float, float] = (-math.radians(165.0), math.radians(165.0))
    """330° of travel, symmetric about the straight leg, so knees point either way."""

    # --- Contact --------------------------------------------------------------------------
    ground_friction: float = 0.8
    """Rubber foot on a hard floor (our choice). MuJoCo takes the larger friction of the two
    geoms, so the floor and the feet both get this value."""
    contact_solref: tuple[float, float] = (0.005, 1.0)
    """Stiffer than MuJoCo's default 0.02: a 45 kg robot sinks under 1 cm (REFERENCE.md)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Cheetah3Params.{f.name} = {value!r}: expected finite numbers")
        positive = (
            "total_mass",
            "thigh_length",
            "shank_length",
            "gear_ratio",
            "knee_chain_ratio",
            "actuator_max_torque",
            "actuator_max_speed",
            "foot_radius",
            "motor_kt",
            "motor_torque_current_factor",
            "current_loop_bandwidth_hz",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"Cheetah3Params.{name} = {getattr(self, name)!r}: expected > 0")
        for name in ("motor_resistance", "copper_loss_factor"):
            if getattr(self, name) < 0:
                raise ValueError(f"Cheetah3Params.{name} = {getattr(self, name)!r}: expected >= 0")
        if self.trunk_mass <= 0:
            raise ValueError(
                f"legs weigh {self.leg_mass * 4:.3f} kg, more than total_mass = "
                f"{self.total_mass!r}: expected legs lighter than the robot"
            )
        if not 0.0 < self.corner_speed_fraction < 1.0:
            raise ValueError(f"corner_speed_fraction = {self.corner_speed_fraction!r}: expected in (0, 1)")

    # --- Derived quantities ---------------------------------------------------------------
    @property
    def leg_mass(self) -> float:
        """Mass of one leg: ab/ad link (with hip and knee actuators), thigh and shank."""
        return self.abad_link_mass + self.thigh_mass + self.shank_mass

    @property
    def trunk_mass(self) -> float:
        return self.total_mass - 4.0 * self.leg_mass

    @property
    def link_mass_all_legs(self) -> float:
        """Thighs and shanks of all four legs (Sec. II-B: 2.7 kg, 6 % of the robot)."""
        return 4.0 * (self.thigh_mass + self.shank_mass)

    @property
    def joint_gear_ratios(self) -> np.ndarray:
        """Motor-to-joint reduction per joint kind (abad, hip, knee)."""
        g = self.gear_ratio
        return np.array([g, g, g * self.knee_chain_ratio])

    @property
    def joint_max_torque(self) -> np.ndarray:
        """Peak joint torque per joint kind (abad, hip, knee), N·m."""
        t = self.actuator_max_torque
        return np.array([t, t, t * self.knee_chain_ratio])

    @property
    def joint_max_speed(self) -> np.ndarray:
        """Max joint speed per joint kind (abad, hip, knee), rad/s."""
        w = self.actuator_max_speed
        return np.array([w, w, w / self.knee_chain_ratio])

    @property
    def joint_armature(self) -> np.ndarray:
        """Reflected rotor inertia per joint kind, I_r · N², kg·m²."""
        return self.rotor_inertia * self.joint_gear_ratios**2

    @property
    def motor_torque_per_amp(self) -> float:
        """N·m of motor torque per A of q-axis (peak phase) current: 1.5 K_t (``motor_kt``)."""
        return self.motor_torque_current_factor * self.motor_kt

    @property
    def motor_loss_resistance(self) -> float:
        """Ω such that the copper loss is this times i_q²: 1.5 R (``copper_loss_factor``)."""
        return self.copper_loss_factor * self.motor_resistance

    @property
    def current_loop_time_constant(self) -> float:
        return 1.0 / (2.0 * math.pi * self.current_loop_bandwidth_hz)

    def hip_position(self, leg: int) -> np.ndarray:
        """Ab/ad axis location of ``leg`` in the body frame."""
        return np.array([FRONT_SIGN[leg] * self.hip_x, SIDE_SIGN[leg] * self.hip_y, 0.0])

    @property
    def hip_positions(self) -> np.ndarray:
        """(4, 3) ab/ad axis locations in the body frame, legs FR, FL, HR, HL."""
        return np.stack([self.hip_position(i) for i in range(4)])


def nominal_joint_angles(
    params: Cheetah3Params | None = None, height: float = 0.45, knees: str = "forward"
) -> np.ndarray:
    """Joint angles (12,) that put each foot straight below its hip at ``height`` (m,
    trunk origin above the ground, contact point of the foot on the ground)."""
    p = params or Cheetah3Params()
    if knees not in ("forward", "backward"):
        raise ValueError(f"knees = {knees!r}: expected 'forward' or 'backward'")
    l1, l2 = p.thigh_length, p.shank_length
    reach = height - p.foot_radius
    if not 0.05 < reach < l1 + l2 - 1e-3:
        raise ValueError(
            f"height = {height!r}: expected between {0.05 + p.foot_radius:.3f} "
            f"and {l1 + l2 + p.foot_radius:.3f} m"
        )
    cos_knee = (reach**2 - l1**2 - l2**2) / (2 * l1 * l2)
    knee = math.acos(max(-1.0, min(1.0, cos_knee)))
    sign = 1.0 if knees == "forward" else -1.0
    knee *= sign
    # Foot x in the hip frame: -l1 sin(h) - l2 sin(h + k) = 0.
    hip = -math.atan2(l2 * math.sin(knee), l1 + l2 * math.cos(knee))
    return np.tile([0.0, hip, knee], 4)


def leg_link_frames(p: Cheetah3Params, leg: int) -> dict[str, np.ndarray]:
    """Joint origins and link COMs of one leg, each in its parent body's frame."""
    side = SIDE_SIGN[leg]
    return {
        "abad_pos": p.hip_position(leg),
        "abad_com": np.array([0.0, side * p.abad_link_com, 0.0]),
        "thigh_pos": np.array([0.0, side * p.abad_offset, 0.0]),
        "thigh_com": np.array([0.0, 0.0, -p.thigh_com_fraction * p.thigh_length]),
        "shank_pos": np.array([0.0, 0.0, -p.thigh_length]),
        "shank_com": np.array([0.0, 0.0, -p.shank_com_fraction * p.shank_length]),
        "foot_pos": np.array([0.0, 0.0, -p.shank_length]),
    }


__all__ = [
    "Cheetah3Params",
    "LEG_NAMES",
    "JOINT_KINDS",
    "JOINT_NAMES",
    "FRONT_SIGN",
    "SIDE_SIGN",
    "GRAVITY",
    "nominal_joint_angles",
    "leg_link_frames",
]
