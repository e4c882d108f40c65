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


def render_video_subprocess(qpos: np.ndarray, path: str | os.PathLike, *, dt: float, fps: int = 30,
                            width: int = 480, height: int = 360, robot_xml: str | None = None,
                            timeout: float = 900.0) -> Path:
    """`render_video` of the embedded humanoid (or `robot_xml`) in a fresh process with
    `MUJOCO_GL=egl` (unless set): MuJoCo picks its GL backend at import, so a process that imported
    mujoco without it cannot render offscreen. Raises `RenderUnavailable` with the child's message."""
    import subprocess
    import sys
    import tempfile

    path = Path(path)
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "traj.npz"
        np.savez(npz, qpos=np.asarray(qpos), dt=dt, fps=fps, width=width, height=height,
                 robot_xml=robot_xml or "")
        env = dict(os.environ)
        env.setdefault("MUJOCO_GL", "egl")
        env.setdefault("JAX_PLATFORMS", "cpu")
        proc = subprocess.run([sys.executable, "-m", "wbqp_jax.control.render", str(npz), str(path)], env=env,
                              capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        msg = (proc.stdout + proc.stderr).strip().splitlines()
        raise RenderUnavailable(msg[-1] if msg else f"renderer exited with {proc.returncode}")
    return path


def _main(argv: list[str]) -> int:
    from wbqp_jax.robots import load_humanoid, load_robot, BoxCorners

    z = np.load(argv[0])
    xml = str(z["robot_xml"])
    robot = load_humanoid() if not xml else load_robot(xml, supports=("left_foot", "right_foot"), lattice=BoxCorners())
    try:
        render_video(robot, z["qpos"], argv[1], dt=float(z["dt"]), fps=int(z["fps"]), width=int(z["width"]),
                     height=int(z["height"]))
    except RenderUnavailable as e:
        print(f"RenderUnavailable: {e}")
        return 3
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(_main(sys.argv[1:]))
