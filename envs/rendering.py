"""Rendering for the environments: offscreen frames (``rgb_array``) and MuJoCo's viewer
(``human``).

``import mujoco`` picks its OpenGL backend from ``MUJOCO_GL`` once, at import time, and
``mujoco.Renderer`` always uses that choice. Offscreen frames here create their own context
instead: the backend named by ``MUJOCO_GL`` when the user chose one, else EGL (headless,
GPU or Mesa), and ``MUJOCO_GL`` is then set to ``egl`` so that later renderers agree.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np


def _gl_context_class():
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend:
        os.environ["MUJOCO_GL"] = backend = "egl"
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend in ("glfw", "glx", "enable", "enabled", "on", "true", "1"):
        from mujoco.glfw import GLContext
    else:
        raise ValueError(f"MUJOCO_GL = {backend!r}: expected egl, osmesa or glfw for offscreen rendering")
    return GLContext


class OffscreenRenderer:
    """RGB frames of one model from a fixed camera (by id), through an offscreen buffer."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 4000):
        vis = model.vis.global_
        if width > vis.offwidth or height > vis.offheight:
            raise ValueError(f"render size {width}x{height}: expected at most the model's offscreen "
                             f"buffer {vis.offwidth}x{vis.offheight}")
        self.model = model
        self.width, self.height = int(width), int(height)
        self._ctx = _gl_context_class()(self.width, self.height)
        self._ctx.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option = mujoco.MjvOption()
        """Visual options (groups shown); tasks adjust them before each frame."""
        self._camera = mujoco.MjvCamera()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """A fresh (height, width, 3) uint8 frame. Refreshes positions first (after
        ``mj_step`` the frames in ``data`` belong to the start of the last substep); that
        touches only derived quantities, never the state the next step starts from."""
        m = self.model
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        mujoco.mj_tendon(m, data)
        self._ctx.make_current()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(m, data, self.option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanViewer:
    """MuJoCo's passive viewer, synced once per environment step at real time."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, camera_id: int):
        if not has_display():
            raise RuntimeError("render_mode='human' needs a display (DISPLAY and WAYLAND_DISPLAY are "
                               "unset): use render_mode='rgb_array' for offscreen frames")
        import mujoco.viewer

        self._viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        self._viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._viewer.cam.fixedcamid = camera_id
        self._wall = None

    def sync(self, sim_time: float, set_option=None) -> None:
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
            if set_option is not None:
                with self._viewer.lock():
                    set_option(self._viewer.opt)
            self._viewer.sync()

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
