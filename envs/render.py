"""Offscreen RGB rendering of env states with C MuJoCo (`MUJOCO_GL=egl` on headless machines)."""

from __future__ import annotations

import mujoco
import numpy as np


class StateRenderer:
    """Renders a robot at a given `qpos` with a camera that tracks the base body."""

    def __init__(self, mj_model: mujoco.MjModel, base_body: int, *, width: int = 320, height: int = 240):
        self.model = mj_model
        self.data = mujoco.MjData(mj_model)
        self.renderer = mujoco.Renderer(mj_model, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = base_body
        self.camera.distance = 3.0
        self.camera.elevation = -15.0
        self.camera.azimuth = 135.0

    def render(self, qpos: np.ndarray) -> np.ndarray:
        self.data.qpos[:] = np.asarray(qpos, dtype=np.float64)
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()
