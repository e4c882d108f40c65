"""Offscreen video of MJX-computed states, rendered by C MuJoCo (`MUJOCO_GL=egl` headless).

The states come from `simulate` (one per control tick); C MuJoCo only draws them. If no OpenGL
context can be made, `render_video` raises `RenderUnavailable` with the reason, and callers say so
plainly and carry on with the plots.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from wbqp_jax.robots import Robot


class RenderUnavailable(RuntimeError):
    """No offscreen OpenGL context (set MUJOCO_GL=egl, or osmesa) or no video writer."""


def render_video(robot: Robot, qpos: np.ndarray, path: str | os.PathLike, *, dt: float, fps: int = 30,
                 width: int = 480, height: int = 360, camera: str | None = "track",
                 labels: list[str] | None = None) -> Path:
    """Write an MP4 of the trajectory `qpos` (T, nq) sampled every `dt` seconds.

    Frames are subsampled to `fps`. `camera` names a model camera (default: the tracking camera of
    the embedded humanoid; falls back to a free camera following the root body if absent).
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != robot.nq:
        raise ValueError(f"qpos must have shape (T, nq={robot.nq}), got {qpos.shape}")
    try:
        import imageio.v2 as imageio
    except ImportError as e:  # pragma: no cover - imageio is a dependency
        raise RenderUnavailable(f"imageio is not installed: {e}") from e
    mm = robot.mj_model
    try:
        renderer = mujoco.Renderer(mm, height=height, width=width)
    except Exception as e:  # noqa: BLE001 - any GL failure means "no rendering here"
        raise RenderUnavailable(f"no offscreen OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {e}") from e
    cam: int | mujoco.MjvCamera
    cam_id = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_CAMERA, camera) if camera else -1
    if cam_id >= 0:
        cam = cam_id
    else:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = robot.root_body_id
        cam.distance, cam.elevation, cam.azimuth = 3.0, -10.0, 90.0
    d = mujoco.MjData(mm)
    stride = max(1, int(round(1.0 / (fps * dt))))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = []
    try:
        for k in range(0, qpos.shape[0], stride):
            if not np.all(np.isfinite(qpos[k])):
                break
            d.qpos[:] = qpos[k]
            mujoco.mj_forward(mm, d)
            renderer.update_scene(d, camera=cam)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    if not frames:
        raise RenderUnavailable("no finite state to render")
    try:
        imageio.mimwrite(path, frames, fps=max(1, int(round(1.0 / (stride * dt)))), macro_block_size=8)
    except Exception as e:  # noqa: BLE001 - a missing ffmpeg backend
        raise RenderUnavailable(f"could not write {path}: {e}") from e
    return path
