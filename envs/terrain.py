"""Terrain and props that tasks add to the robot's ``MjSpec`` before it is compiled.

Every world geom that the robot may touch uses the world collision group
(``WORLD_CONTYPE`` / ``WORLD_CONAFFINITY``) and the robot parameters' ground friction and
contact ``solref``; a geom without them would let the feet fall through. Props that must
not collide (the rope, its anchor) have ``contype = conaffinity = 0``.

Pieces (frames: world x forward, z up; the robot starts at the origin facing +x):

* :func:`add_treadmill` — a belt (a static box whose top is at z = 0) with a surface
  velocity (``geom/surfacevel``, MuJoCo ≥ 3.11): friction drives the feet along the belt,
  as on a real treadmill, with no extra degree of freedom. The floor around it is lowered
  by ``deck_height``, so a robot that walks off the belt steps down off the deck.
* :func:`add_stairs` — a straight staircase of ``steps`` boxes (rise, run, width) rising
  along +x from ``start_x``, then a platform at the top.
* :func:`add_rope` — a mocap anchor, a spatial tendon from the anchor to the trunk's
  ``rope_attach`` site (drawn in renders), and a tendon actuator whose control is the rope
  tension in N (it can only pull). The simulator writes ``data.ctrl[:12]`` only, so the
  rope's control is ``data.ctrl[12]``. Rope and anchor (geom and site) are in visual group
  ``ROPE_GROUP`` (3), which renderers show only while the rope pulls (sites of group 3 are
  never drawn: the anchor's sphere geom marks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from cheetah3_gym.envs.validation import is_real
from cheetah3_gym.plant.models import WORLD_CONAFFINITY, WORLD_CONTYPE
from cheetah3_gym.plant.params import Cheetah3Params

BELT_GEOM = "treadmill_belt"
ROPE_TENDON = "rope"
ROPE_ACTUATOR = "rope_pull"
ROPE_ANCHOR_BODY = "rope_anchor"
ROPE_ANCHOR_SITE = "rope_anchor"
ROPE_ATTACH_SITE = "rope_attach"
ROPE_GROUP = 3
"""Visual group of the rope and its anchor: hidden by default, shown while the rope pulls
(renderers switch the group; transparency would still cast shadows)."""

_RGBA_BELT = [0.15, 0.16, 0.18, 1.0]
_RGBA_DECK = [0.45, 0.47, 0.5, 1.0]
_RGBA_STEP = [0.72, 0.62, 0.48, 1.0]
_RGBA_PLATFORM = [0.55, 0.7, 0.55, 1.0]
_RGBA_ROPE = [0.95, 0.75, 0.1, 1.0]


def add_sky(spec: mujoco.MjSpec) -> None:
    """A gradient skybox (renders only)."""
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.95, 0.97, 1.0],
        width=256,
        height=256,
    )


def _world_contact(params: Cheetah3Params) -> dict:
    return dict(
        friction=[params.ground_friction, 0.005, 0.0001],
        solref=list(params.contact_solref),
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
    )


@dataclass(frozen=True)
class TreadmillGeometry:
    length: float = 4.0
    """m along x. Own choice: about 6 body lengths, room for speed transients."""
    width: float = 1.2
    """m along y. Own choice: about 2.5 stance widths."""
    deck_height: float = 0.15
    """m, belt top above the surrounding floor (a treadmill deck)."""
    center_x: float = 0.0
    """m, belt centre; the robot starts at the origin."""

    def __post_init__(self) -> None:
        for name, lo in (("length", 1.0), ("width", 0.6)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= lo):
                raise ValueError(f"treadmill {name} = {v!r}: expected a finite number >= {lo} m")
        if not (math.isfinite(self.deck_height) and 0.0 < self.deck_height <= 0.5):
            raise ValueError(f"deck_height = {self.deck_height!r}: expected a number in (0, 0.5] m")

    def contains(self, x: float, y: float) -> bool:
        """True when (x, y) lies over the belt."""
        return abs(x - self.center_x) <= self.length / 2 and abs(y) <= self.width / 2


def add_treadmill(spec: mujoco.MjSpec, geometry: TreadmillGeometry, params: Cheetah3Params) -> None:
    """Belt with its top at z = 0 and the floor lowered by ``deck_height``.

    The belt's surface velocity is set at run time (``model.geom_surfacevel``); the model's
    ``flg_surfacevel`` must then be set after compiling (MuJoCo sets it only when a geom
    has a non-zero surface velocity in the spec)."""
    g = geometry
    floor = spec.geom("floor")
    if floor is not None:
        floor.pos = [0.0, 0.0, -g.deck_height]
    contact = _world_contact(params)
    half_h = g.deck_height / 2
    spec.worldbody.add_geom(
        name=BELT_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[g.length / 2, g.width / 2, half_h],
        pos=[g.center_x, 0.0, -half_h],
        rgba=_RGBA_BELT,
        **contact,
    )
    # Side rails of the deck (visual only: the belt is the whole walking surface).
    rail_w = 0.08
    for side in (-1.0, 1.0):
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[g.length / 2 + 0.1, rail_w / 2, half_h + 0.005],
            pos=[g.center_x, side * (g.width / 2 + rail_w / 2), -half_h + 0.005],
            rgba=_RGBA_DECK,
            contype=0,
            conaffinity=0,
        )
    # Marks on the rails every 0.5 m (the belt itself is static; only its surface moves).
    n = int(g.length / 0.5)
    for i in range(n + 1):
        x = g.center_x - g.length / 2 + i * 0.5
        for side in (-1.0, 1.0):
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.01, rail_w / 2, 0.002],
                pos=[x, side * (g.width / 2 + rail_w / 2), 0.01],
                rgba=[0.9, 0.9, 0.9, 1.0],
                contype=0,
                conaffinity=0,
            )


@dataclass(frozen=True)
class StairsGeometry:
    rise: float = 0.178
    """m per step: US standard 7 in (paper Sec. IV-C)."""
    run: float = 0.279
    """m per step: US standard 11 in (paper Sec. IV-C)."""
    steps: int = 4
    """Number of steps below the platform. Own choice (the paper does not give the count)."""
    width: float = 1.5
    """m. Own choice: about three stance widths, so sideways drift matters but is not fatal."""
    start_x: float = 0.8
    """m, front edge of the first step ahead of the robot's start (the trunk origin at x = 0;
    its front feet are about 0.3 m ahead, so they meet the first riser after ~0.5 m)."""
    platform_length: float = 1.5
    """m, the landing at the top: more than a body and legs' length (about 1 m)."""

    def __post_init__(self) -> None:
        # (Messages name the task keywords: ``stairs_width`` is the width's.)
        for name, key, lo, hi, interval in (
            ("rise", "rise", 0.0, 0.25, "(0, 0.25]"),
            ("run", "run", 0.15, 1.0, "[0.15, 1.0]"),
            ("width", "stairs_width", 0.6, 10.0, "[0.6, 10]"),
            ("start_x", "start_x", 0.5, 10.0, "[0.5, 10]"),
            ("platform_length", "platform_length", 1.0, 20.0, "[1, 20]"),
        ):
            v = getattr(self, name)
            lo_open = interval.startswith("(")
            if not (is_real(v) and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
                raise ValueError(f"{key} = {v!r}: expected a number in {interval} m")
            object.__setattr__(self, name, float(v))
        v = self.steps
        if not (isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and 1 <= v <= 30):
            raise ValueError(f"steps = {v!r}: expected an int in [1, 30]")
        object.__setattr__(self, "steps", int(v))

    @property
    def platform_x(self) -> float:
        """x of the platform's front edge (top of the last riser)."""
        return self.start_x + self.steps * self.run

    @property
    def platform_z(self) -> float:
        return self.steps * self.rise

    @property
    def end_x(self) -> float:
        return self.platform_x + self.platform_length

    def surface_height(self, x: float) -> float:
        """Height of the walking surface under x (0 before the stairs)."""
        if x < self.start_x:
            return 0.0
        if x >= self.end_x:
            return 0.0
        k = min(self.steps, int((x - self.start_x) // self.run) + 1)
        return k * self.rise


def add_stairs(spec: mujoco.MjSpec, geometry: StairsGeometry, params: Cheetah3Params) -> None:
    """Steps as solid boxes from the floor up (no overlaps), then the platform."""
    g = geometry
    contact = _world_contact(params)
    for i in range(g.steps):
        top = (i + 1) * g.rise
        x0 = g.start_x + i * g.run
        spec.worldbody.add_geom(
            name=f"step_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[g.run / 2, g.width / 2, top / 2],
            pos=[x0 + g.run / 2, 0.0, top / 2],
            rgba=_RGBA_STEP,
            **contact,
        )
    top = g.platform_z
    spec.worldbody.add_geom(
        name="platform",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[g.platform_length / 2, g.width / 2, top / 2],
        pos=[g.platform_x + g.platform_length / 2, 0.0, top / 2],
        rgba=_RGBA_PLATFORM,
        **contact,
    )


def add_rope(spec: mujoco.MjSpec, max_tension: float) -> None:
    """Mocap anchor + spatial tendon to ``rope_attach`` + a pulling tendon actuator.

    The actuator's gain is −1, so ``ctrl = T ≥ 0`` shortens the tendon with tension T (N):
    a tendon actuator's generalised force is (∂L/∂q)ᵀ · force, and a negative force pulls
    the two ends together."""
    anchor = spec.worldbody.add_body(name=ROPE_ANCHOR_BODY, mocap=True, pos=[-1.0, 0.0, 0.6])
    # The site in the rope's group too: in group 0 (the default) renders drew it, as a grey
    # dot, where the last pull had left the anchor, also while the rope was slack.
    anchor.add_site(name=ROPE_ANCHOR_SITE, size=[0.02, 0.02, 0.02], group=ROPE_GROUP)
    anchor.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.04, 0, 0],
        rgba=[0.3, 0.2, 0.1, 1.0],
        contype=0,
        conaffinity=0,
        mass=0.0,
        density=0.0,
        group=ROPE_GROUP,
    )
    tendon = spec.add_tendon(name=ROPE_TENDON)
    tendon.group = ROPE_GROUP
    tendon.wrap_site(ROPE_ANCHOR_SITE)
    tendon.wrap_site(ROPE_ATTACH_SITE)
    tendon.width = 0.012
    tendon.rgba = _RGBA_ROPE
    act = spec.add_actuator(name=ROPE_ACTUATOR, target=ROPE_TENDON, trntype=mujoco.mjtTrn.mjTRN_TENDON)
    act.dyntype = mujoco.mjtDyn.mjDYN_NONE
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.gainprm[0] = -1.0
    act.biastype = mujoco.mjtBias.mjBIAS_NONE
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = [0.0, float(max_tension)]
