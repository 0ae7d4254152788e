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
    """Frames of world 0 (robot, EE target and current EE as spheres), written as GIF or MP4."""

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
        import mujoco
        import numpy as np

        self.count += 1
        if self.count % self.every:
            return
        sim = self.env.sim
        self.data.qpos[:] = sim.qpos[0].detach().cpu().double().numpy()
        mujoco.mj_forward(self.model, self.data)
        self.camera.lookat[:] = self.data.qpos[:3]
        self.renderer.update_scene(self.data, camera=self.camera)
        cmd = self.env.command_manager.primary
        scene = self.renderer.scene
        for pos, rgba in ((cmd.target_pos_w[0], (0.1, 0.9, 0.2, 0.8)), (self.env.state.ee_pos_w[0], (0.9, 0.2, 0.1, 0.8))):
            if scene.ngeom < scene.maxgeom:
                mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.04, 0, 0]),
                                    pos.detach().cpu().double().numpy(), np.eye(3).flatten(), np.array(rgba, dtype=np.float32))
                scene.ngeom += 1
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
