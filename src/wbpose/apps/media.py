"""Rollout videos and error histograms for play.py (optional: OpenGL, pillow, imageio, matplotlib).

Videos render world 0 with MuJoCo's offscreen renderer. MuJoCo picks its OpenGL backend when it
is first imported, so ``choose_gl_backend()`` must run before anything imports mujoco: it
probes EGL, then OSMesa, in a subprocess and sets ``MUJOCO_GL`` to the first that works. A GIF
is written with pillow, an MP4 with imageio and an ffmpeg encoder (imageio-ffmpeg's bundled
binary, or PyAV); ``require_video_writer`` checks for them before the rollout.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from wbpose.errors import ConfigError
from wbpose.extras import require
from wbpose.io import atomic_path

_PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\".1\"/>"
          "</worldbody></mujoco>'); r = mujoco.Renderer(m, 8, 8); r.update_scene(mujoco.MjData(m)); r.render()")


def choose_gl_backend() -> str:
    """Set MUJOCO_GL to a working offscreen backend (EGL, else OSMesa) or explain what is missing."""
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    tried = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    for backend in tried:
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=120)
        if probe.returncode == 0:
            os.environ["MUJOCO_GL"] = backend
            os.environ["PYOPENGL_PLATFORM"] = backend
            return backend
    raise ConfigError(f"video=true needs offscreen OpenGL for MuJoCo's renderer; none works here (tried "
                      f"{', '.join(t.upper() for t in tried)}). Install EGL (e.g. Debian libegl1) or OSMesa "
                      f"(libosmesa6), or set MUJOCO_GL to a backend that works.")


def copy_world_zero(env, data) -> None:
    """World 0's pose into a C MuJoCo MjData of the env's model, its kinematics computed."""
    import mujoco

    data.qpos[:] = env.sim.qpos[0].detach().cpu().double().numpy()
    mujoco.mj_forward(env.sim.mjm, data)


def add_pose_markers(scene, env, axis_length: float = 0.12) -> None:
    """World 0's EE target (green) and current EE pose (red) into ``scene`` (an MjvScene: a
    renderer's, or a viewer's ``user_scn``, which starts empty each call): a sphere at each
    position and the frame's three axes (x, y, z) as thin capsules, as far as the scene has room."""
    import mujoco
    import numpy as np
    import torch

    from wbpose.utils.math import quat_apply

    cmd = env.command_manager.primary
    if not hasattr(cmd, "target_pos_w"):  # a command without an EE target (locomotion): nothing to draw
        return
    poses = ((cmd.target_pos_w[0], cmd.target_quat_w[0], (0.1, 0.9, 0.2, 0.8)),
             (env.state.ee_pos_w[0], env.state.ee_quat_w[0], (0.9, 0.2, 0.1, 0.8)))
    eye = np.eye(3).flatten()
    for pos, quat, rgba in poses:
        axes = quat_apply(quat.expand(3, 4), torch.eye(3, dtype=quat.dtype, device=quat.device)) * axis_length  # rows: the frame's x, y, z
        origin = pos.detach().cpu().double().numpy()
        color = np.array(rgba, dtype=np.float32)
        if scene.ngeom < scene.maxgeom:
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.03, 0, 0]),
                                origin, eye, color)
            scene.ngeom += 1
        for axis in axes.detach().cpu().double().numpy():
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, color)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.006, origin, origin + axis)
            scene.ngeom += 1


class Viewer:
    """MuJoCo's passive viewer on world 0 of a rollout, with the EE target and the current EE
    pose drawn as frames (``add_pose_markers``), paced to the policy's real time. Closing its
    window leaves the rollout running headless."""

    def __init__(self, env):
        import mujoco
        import mujoco.viewer

        self.env = env
        self.data = mujoco.MjData(env.sim.mjm)
        copy_world_zero(env, self.data)
        self.handle = mujoco.viewer.launch_passive(env.sim.mjm, self.data)
        self._last = None

    def capture(self) -> None:
        import time

        if not self.handle.is_running():
            return
        with self.handle.lock():
            copy_world_zero(self.env, self.data)
            self.handle.user_scn.ngeom = 0
            add_pose_markers(self.handle.user_scn, self.env)
        self.handle.sync()
        now = time.monotonic()
        if self._last is not None:  # no faster than the robot would move
            time.sleep(max(0.0, self.env.step_dt - (now - self._last)))
        self._last = time.monotonic()

    def close(self) -> None:
        self.handle.close()


def check_display(key: str = "viewer") -> None:
    """A window needs a display: refused before anything is built where there is none."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError(f"{key}=true needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
                          f"video=true records world 0 headless instead")


def require_video_writer(path: Path) -> None:
    """ConfigError naming the package to install unless a video of ``path``'s format (.gif or
    .mp4) can be written here: checked with the arguments, not after the rollout."""
    if Path(path).suffix.lower() == ".mp4":
        require("imageio", f"video_file={path}")
        # imageio writes MP4 through PyAV or through the ffmpeg binary that imageio-ffmpeg bundles
        require(("imageio_ffmpeg", "av"), f"video_file={path} (an ffmpeg encoder)")
    else:
        require("PIL", "video=true (a GIF)")


def write_video(frames: list, path: Path, fps: int) -> Path:
    """RGB frames (H x W x 3 uint8 arrays) as a GIF or MP4 at ``fps``, atomically."""
    require_video_writer(path)
    if path.suffix.lower() == ".mp4":
        import imageio.v3 as iio

        with atomic_path(path) as tmp:
            iio.imwrite(tmp, frames, fps=fps)
    else:
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        with atomic_path(path) as tmp:
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


class VideoRecorder:
    """Frames of world 0 (robot, EE target and current EE pose as frames), written as GIF or MP4."""

    def __init__(self, env, path: Path, width: int = 480, height: int = 360, every: int = 2):
        import mujoco

        self.env, self.path, self.every = env, path, max(1, every)
        self.model = env.sim.mjm
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.distance, self.camera.azimuth, self.camera.elevation = 3.2, 135.0, -20.0
        self.frames = []
        self.count = 0
        if path.suffix.lower() not in (".gif", ".mp4"):
            raise ConfigError(f"video file must end in .gif or .mp4, got {path.name}")

    def capture(self) -> None:
        self.count += 1
        if self.count % self.every:
            return
        copy_world_zero(self.env, self.data)
        self.camera.lookat[:] = self.data.qpos[:3]
        self.renderer.update_scene(self.data, camera=self.camera)
        add_pose_markers(self.renderer.scene, self.env)
        self.frames.append(self.renderer.render().copy())

    def save(self) -> Path:
        if not self.frames:
            raise ConfigError("no video frames were recorded")
        return write_video(self.frames, self.path, round(1.0 / (self.env.step_dt * self.every)))


def save_histograms(result: dict, records: dict, path: Path) -> Path:
    """Histograms of the window position (cm) and orientation (deg) errors, as a PNG."""
    require("matplotlib", "plot=true")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, key, label in ((axes[0], "pos_window_cm", "position error (cm)"),
                           (axes[1], "rot_window_deg", "orientation error (deg)")):
        values = records[key]
        ax.hist(values, bins=40, color="#3b6ea8")
        ax.set_xlabel(label)
        ax.set_ylabel("commands")
        if values:
            mean = sum(values) / len(values)
            ax.axvline(mean, color="k", lw=1)
            ax.set_title(f"mean {mean:.2f}, n={len(values)}", fontsize=9)
    fig.suptitle(f"{result['task']}: errors over the reward window ({result['policy']})", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
