"""Rendering for the environments: offscreen frames (``rgb_array``) and MuJoCo's viewer
(``human``).

``import mujoco`` picks its OpenGL backend from ``MUJOCO_GL`` once, at import time, and
``mujoco.Renderer`` always uses that choice. Offscreen frames here create their own context
instead, of the backend :func:`select_gl_backend` gives: the one named by ``MUJOCO_GL`` when
the user chose one, else EGL (headless, GPU or Mesa). That function is the one place in the
environments that writes ``os.environ``: where rendering is requested (an env made with
``render_mode="rgb_array"``, :func:`check_offscreen_rendering`) and nothing else was chosen,
it sets ``MUJOCO_GL=egl`` (``setdefault`` semantics: a value already set is kept; an empty
one counts as unset), before any GL context is made, so that later renderers agree.

The task worlds change three things of the robot model's look (renders only; nothing here
touches the physics): :func:`setup_scene_spec` replaces the world-fixed overhead sun by a
slanted one that follows the trunk, and turns the floor's reflection off;
:func:`setup_scene_model` shrinks the sun's shadow map to a box around the robot. With the
sun fixed at the origin, straight overhead, and its shadow map spanning ±``stat.extent``
(about ±5.5 m), renders showed dark wedges and stripes on the floor behind the robot
(samples outside or at the edge of the shadow map), shadow acne on the trunk's top, black
stair risers (vertical faces got no sunlight), and a pale mirror image of the robot in the
floor. Tasks can add decorations to the scene after it is built (``decorate``: the
treadmill's belt marks, which move with the belt surface).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

_WINDOW_BACKENDS = ("glfw", "glx", "enable", "enabled", "on", "true", "1")
SYSTEM_LIBRARIES = (
    "Mesa's EGL and GL (Debian/Ubuntu: libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri; or a GPU driver's EGL)"
)
"""What offscreen rendering with the default ``MUJOCO_GL=egl`` needs on the system."""


class RenderingError(RuntimeError):
    """Offscreen rendering cannot work here (backend, display or system libraries); the
    message says what to install or set."""


DEFAULT_GL_BACKEND = "egl"
"""The OpenGL backend of offscreen frames when ``MUJOCO_GL`` is unset (headless)."""


def select_gl_backend() -> str:
    """The OpenGL backend for offscreen frames, lower case: ``MUJOCO_GL`` when set (and not
    blank), else ``DEFAULT_GL_BACKEND``, which is then written to ``MUJOCO_GL``
    (``os.environ.setdefault`` semantics, an empty value counting as unset), so that every
    later renderer of the process, ``mujoco.Renderer`` included, agrees. The only write of
    ``os.environ`` in the environments; called where rendering is requested, before a GL
    context is made."""
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend:
        os.environ["MUJOCO_GL"] = backend = DEFAULT_GL_BACKEND
    return backend


def _gl_context_class():
    backend = select_gl_backend()
    if backend in _WINDOW_BACKENDS and not has_display():
        raise RenderingError(
            f"MUJOCO_GL={backend} renders through a window and needs a display "
            "(DISPLAY and WAYLAND_DISPLAY are unset): set MUJOCO_GL=egl (or osmesa) "
            "for offscreen rendering"
        )
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend in _WINDOW_BACKENDS:
            from mujoco.glfw import GLContext
        else:
            raise RenderingError(f"MUJOCO_GL={backend}: expected egl, osmesa or glfw for offscreen rendering")
    except (ImportError, OSError, AttributeError) as exc:
        raise RenderingError(_missing_library_message(backend, exc)) from exc
    return GLContext


def _missing_library_message(backend: str, exc: BaseException) -> str:
    need = {"egl": SYSTEM_LIBRARIES, "osmesa": "the OSMesa library (Debian/Ubuntu: libosmesa6)"}.get(
        backend, "GLFW and a display"
    )
    detail = " ".join(str(exc).split()) or type(exc).__name__
    return f"offscreen rendering with MUJOCO_GL={backend} failed ({detail}): it needs {need}"


def check_offscreen_rendering() -> None:
    """Make and free a small offscreen context (about 50 ms), so that a run that will render
    fails before it starts, with a ``RenderingError`` that says what is missing."""
    import mujoco

    backend = select_gl_backend()
    ctx = _gl_context_class()
    try:
        gl = ctx(16, 16)
        gl.make_current()
        model = mujoco.MjModel.from_xml_string("<mujoco/>")
        con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        con.free()
        gl.free()
    except (mujoco.FatalError, RuntimeError, OSError, AttributeError, ImportError) as exc:
        raise RenderingError(_missing_library_message(backend, exc)) from exc


SUN_LIGHT = "sun"
"""The robot model's world-fixed light (switched off in task worlds)."""
TRACKING_SUN_LIGHT = "tracking_sun"
"""The task worlds' sun, on the trunk."""
SUN_DIRECTION = (0.3, 0.45, -1.0)
"""World direction the sunlight travels: down, toward +x (so that stair risers, which face
−x, are lit) and toward +y (so that faces seen by the tracking camera, at −y, are lit)."""
SUN_DISTANCE_M = 3.0
"""Distance of the sun (the eye of its shadow map) from the trunk, against its direction."""
SHADOW_HALF_SIZE_M = 2.5
"""Half size of the sun's shadow map, m: the robot, its shadow and what is near it."""


def setup_scene_spec(spec: mujoco.MjSpec) -> None:
    """Lighting of a task world (module docstring): the robot model's world-fixed ``sun``
    is switched off and ``tracking_sun``, a directional light on the trunk with ``mode =
    trackcom`` (it keeps its offset from the robot's centre of mass; its direction stays
    fixed in the world), takes its place; the floor material's reflectance is set to 0."""
    sun = spec.light(SUN_LIGHT)
    if sun is not None:
        # (Switched off rather than deleted: MjSpec.delete of a light crashes MuJoCo 4.0.1.)
        sun.active = False
        sun.castshadow = False
    trunk = spec.body("trunk")
    d = np.asarray(SUN_DIRECTION, dtype=float)
    d /= np.linalg.norm(d)
    trunk.add_light(
        name=TRACKING_SUN_LIGHT,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        dir=d,
        pos=-SUN_DISTANCE_M * d,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        castshadow=True,
    )
    grid = spec.material("grid")
    if grid is not None:
        grid.reflectance = 0.0


SHADOW_MAP_SIZE = 2048
"""Shadow map texels per side: 2.4 mm each over the ±2.5 m map (MuJoCo's default 4096
cost a software renderer a third of a frame more, for the same picture)."""
OFFSCREEN_SAMPLES = 0
"""Multisampling of offscreen frames. MuJoCo's default 4 samples multiply the fragment
work of a software (Mesa llvmpipe) renderer: at 640 × 360 on the CPU, frames of the
stairs task took 136 ms of CPU time with 4 samples and a 4096 shadow map, 51 ms with
neither (the same scene, edges not antialiased)."""


def setup_scene_model(model: mujoco.MjModel) -> None:
    """After compiling: the sun's shadow map covers ±``SHADOW_HALF_SIZE_M`` around the
    sun's axis (MuJoCo sizes it ``vis.map.shadowclip × stat.extent`` when a rendering
    context is made), with ``SHADOW_MAP_SIZE`` texels a side; offscreen frames use
    ``OFFSCREEN_SAMPLES``."""
    model.vis.map.shadowclip = SHADOW_HALF_SIZE_M / max(float(model.stat.extent), 1e-6)
    model.vis.quality.shadowsize = SHADOW_MAP_SIZE
    model.vis.quality.offsamples = OFFSCREEN_SAMPLES


class OffscreenRenderer:
    """RGB frames of one model from a fixed camera (by id), through an offscreen buffer."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 4000):
        vis = model.vis.global_
        if width > vis.offwidth or height > vis.offheight:
            raise ValueError(
                f"render size {width}x{height}: expected at most the model's offscreen "
                f"buffer {vis.offwidth}x{vis.offheight}"
            )
        self.model = model
        self.width, self.height = int(width), int(height)
        backend = select_gl_backend()
        ctx_class = _gl_context_class()
        try:
            self._ctx = ctx_class(self.width, self.height)
            self._ctx.make_current()
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except (mujoco.FatalError, RuntimeError, OSError, AttributeError, ImportError) as exc:
            raise RenderingError(_missing_library_message(backend, exc)) from exc
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option = mujoco.MjvOption()
        """Visual options (groups shown); tasks adjust them before each frame."""
        self._camera = mujoco.MjvCamera()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData, camera_id: int, decorate=None) -> np.ndarray:
        """A fresh (height, width, 3) uint8 frame. Refreshes positions first (after
        ``mj_step`` the frames in ``data`` belong to the start of the last substep); that
        touches only derived quantities, never the state the next step starts from.
        ``decorate(scene)``, when given, adds geoms to the scene before it is drawn."""
        m = self.model
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        mujoco.mj_tendon(m, data)
        self._ctx.make_current()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(
            m, data, self.option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        if decorate is not None:
            decorate(self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


def add_box(scene: mujoco.MjvScene, pos, half_size, rgba) -> bool:
    """Append an axis-aligned box decoration to ``scene``; False when the scene is full."""
    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g,
        mujoco.mjtGeom.mjGEOM_BOX,
        np.asarray(half_size, dtype=float),
        np.asarray(pos, dtype=float),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return True


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanViewer:
    """MuJoCo's passive viewer, synced once per environment step at real time."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, camera_id: int):
        if not has_display():
            raise RuntimeError(
                "render_mode='human' needs a display (DISPLAY and WAYLAND_DISPLAY are "
                "unset): use render_mode='rgb_array' for offscreen frames"
            )
        import mujoco.viewer

        self._viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        self._viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._viewer.cam.fixedcamid = camera_id
        self._wall = None

    def sync(self, sim_time: float, set_option=None, decorate=None) -> None:
        import time

        now = time.perf_counter()
        if self._wall is None or sim_time <= 0.0:
            self._wall = (now, sim_time)
        else:
            w0, t0 = self._wall
            lag = (sim_time - t0) - (now - w0)
            if lag > 0:
                time.sleep(min(lag, 0.1))
        if self._viewer.is_running():
            with self._viewer.lock():
                if set_option is not None:
                    set_option(self._viewer.opt)
                if decorate is not None:
                    self._viewer.user_scn.ngeom = 0
                    decorate(self._viewer.user_scn)
            self._viewer.sync()

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
