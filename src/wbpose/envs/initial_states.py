"""Reset states per terrain cell: (base pose, joint angles) drawn from a dataset.

Two sources:
- ``settle`` (default): robots spawned at q_def at random spots of every cell, PD targets held
  at q_def for ``duration_s``; states whose base tilt (angle between gravity and the
  projected gravity) stays under ``max_tilt_deg`` are kept.
- ``file``: a dataset written by another controller (e.g. a locomotion policy walking the
  terrain, as in the paper). Format: an ``.npz`` with
    qpos  float32 (rows, cols, K, nq)  full MuJoCo qpos (free base in world, then joints)
    valid bool    (rows, cols, K)      which of the K slots hold a usable state
    meta  0-d str                      JSON with at least {"robot": ..., "terrain_key": ...}
    qvel  float32 (rows, cols, K, nv)  optional: the full qvel of each state (zeros without it)
  ``rows``/``cols`` are the terrain grid (difficulty levels x columns).
  ``python -m wbpose.tasks.locomotion.collect_states`` writes such a file from a locomotion
  policy's walk to ``walked_path(robot, terrain)`` in the cache, where ``ResetFromDataset``'s
  ``settle`` source looks first (it says so in one line), the settled states its fallback.

Datasets are cached on disk (``$WBPOSE_CACHE`` or ``~/.cache/wbpose``) keyed by robot,
terrain and settle parameters. ``InitialStates.sample(levels, types)`` draws for each world a
valid state of its cell with integer arithmetic only (it runs inside a captured step).
"""

from __future__ import annotations

import gc
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import torch

from wbpose.io import atomic_path

CACHE_VERSION = 1


def cache_dir() -> Path:
    return Path(os.environ.get("WBPOSE_CACHE", Path.home() / ".cache" / "wbpose"))


def tilt_deg(quat: torch.Tensor) -> torch.Tensor:
    """Angle between gravity and the base z axis (wxyz quaternions)."""
    w, x, y, z = quat.unbind(-1)
    cos = 1.0 - 2.0 * (x * x + y * y)  # z component of the base z axis in the world
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0)))


def settle(robot, terrain, mjm, per_cell: int = 16, duration_s: float = 2.0, max_tilt_deg: float = 55.0,
           spot_range: float = 0.75, seed: int = 0, device: str | None = None) -> dict[str, np.ndarray]:
    """Spawn, hold q_def, keep the stable states (see the module docstring)."""
    import copy

    from wbpose.sim import Simulation
    from wbpose.utils.math import quat_from_euler_xyz

    rows, cols = terrain.cell_origins.shape[:2]
    n = rows * cols * per_cell
    sim = Simulation(copy.copy(mjm), robot, num_worlds=n, device=device)
    dev = sim.torch_device
    gen = torch.Generator(device="cpu").manual_seed(seed)
    origins = torch.as_tensor(terrain.cell_origins, dtype=torch.float32).reshape(rows * cols, 1, 3)
    origins = origins.expand(-1, per_cell, 3).reshape(n, 3)
    offset = (2.0 * torch.rand(n, 2, generator=gen) - 1.0) * spot_range
    yaw = (2.0 * torch.rand(n, generator=gen) - 1.0) * math.pi
    xy = origins[:, :2] + offset
    ground = _footprint_height(terrain, xy, yaw)
    qpos = torch.as_tensor(sim.home_qpos, dtype=torch.float32).expand(n, -1).clone()
    qpos[:, 0:2] = xy
    qpos[:, 2] = ground + robot.spawn_height + 0.03
    qpos[:, 3:7] = quat_from_euler_xyz(torch.zeros(n), torch.zeros(n), yaw)
    sim.reset(torch.ones(n, dtype=torch.bool, device=dev), qpos=qpos.to(dev))
    for _ in range(int(round(duration_s / sim.step_dt))):
        sim.step()
    final = sim.qpos.detach().cpu()
    valid = (tilt_deg(final[:, 3:7]) < max_tilt_deg) & torch.isfinite(final).all(1) & ~sim.unstable().cpu()
    del sim
    gc.collect()  # its device graphs and arrays go now, not at some later (captured) moment
    return {"qpos": final.reshape(rows, cols, per_cell, -1).numpy().astype(np.float32),
            "valid": valid.reshape(rows, cols, per_cell).numpy()}


def _footprint_height(terrain, xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Highest terrain under the robot's footprint (feet and trunk corners)."""
    corners = torch.tensor([[0.45, 0.35], [0.45, -0.35], [-0.45, 0.35], [-0.45, -0.35], [0.0, 0.0]])
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    px = xy[:, None, 0] + c * corners[:, 0] - s * corners[:, 1]
    py = xy[:, None, 1] + s * corners[:, 0] + c * corners[:, 1]
    from wbpose.terrains import HeightMap

    heights = HeightMap(terrain).query(torch.stack((px, py), -1))
    return heights.max(dim=1).values


def dataset_key(robot, terrain, params: dict) -> str:
    h = hashlib.sha256(json.dumps({"v": CACHE_VERSION, "robot": robot.name, "mjcf": Path(robot.mjcf).read_text(),
                                   "q_def": list(robot.default_joint_pos), "motor": list(robot.saturation_effort),
                                   "terrain": terrain.key(),
                                   "params": params}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def walked_path(robot, terrain) -> Path:
    """Where the locomotion collector caches the walked states of this robot and terrain (the
    terrain's key covers its seed and every setting); the file's meta names the policy."""
    return cache_dir() / "initial_states" / f"{robot.name}_walked_{terrain.key()[:16]}.npz"


def save(path: Path, data: dict[str, np.ndarray], meta: dict) -> None:
    extra = {"qvel": data["qvel"]} if data.get("qvel") is not None else {}
    with atomic_path(path) as tmp:
        np.savez(tmp, qpos=data["qpos"], valid=data["valid"], meta=np.array(json.dumps(meta)), **extra)


def load(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {"qpos": f["qpos"].astype(np.float32), "valid": f["valid"].astype(bool)}
            if "qvel" in f.files:
                data["qvel"] = f["qvel"].astype(np.float32)
            meta = json.loads(str(f["meta"]))
    except Exception as exc:
        raise ValueError(f"malformed initial-state file {path}: {exc}") from None
    if data["qpos"].ndim != 4 or data["valid"].shape != data["qpos"].shape[:3]:
        raise ValueError(f"malformed initial-state file {path}: qpos must be (rows, cols, K, nq) and valid (rows, cols, K)")
    if "qvel" in data and (data["qvel"].ndim != 4 or data["qvel"].shape[:3] != data["valid"].shape):
        raise ValueError(f"malformed initial-state file {path}: qvel must be (rows, cols, K, nv)")
    return data, meta


def load_or_settle(robot, terrain, mjm, device=None, solver: dict | None = None, **params) -> dict[str, np.ndarray]:
    """The cached dataset of these settings, else settled (on ``mjm``, as it is) and cached.
    ``solver``: the contact options set in place of the MJCF's (env.sim's cone, impratio), which
    key the cache too; none: the key of the MJCF's."""
    key = dataset_key(robot, terrain, {**params, "solver": solver} if solver else params)
    path = cache_dir() / "initial_states" / f"{robot.name}_{key}.npz"
    if path.is_file():
        try:
            return load(path)[0]
        except ValueError:
            pass  # a broken cache file is rebuilt
    from wbpose.startup import timed

    with timed("initial states settled") as took:
        data = settle(robot, terrain, mjm, device=device, **params)
    save(path, data, {"robot": robot.name, "terrain_key": terrain.key(), "params": params, "solver": solver or {},
                      "source": "settle"})
    valid = data["valid"]
    print(f"initial states: settled {valid.size} robots in {took['seconds']:.0f} s, kept {int(valid.sum())} "
          f"({100.0 * valid.mean():.0f} %), cached in {path}")
    return data


class InitialStates:
    """Per-cell reset states on the device, sampled without host syncs."""

    def __init__(self, data: dict[str, np.ndarray], fallback_qpos: torch.Tensor, cell_origins: torch.Tensor,
                 device):
        qpos = torch.as_tensor(data["qpos"], dtype=torch.float32)
        valid = torch.as_tensor(data["valid"], dtype=torch.bool)
        self.rows, self.cols, self.k, nq = qpos.shape
        # valid slots first in each cell, so slot = randint % count picks among them only
        order = torch.argsort((~valid).to(torch.int8), dim=-1, stable=True)
        self.qpos = torch.gather(qpos, 2, order[..., None].expand_as(qpos)).to(device)
        self.qvel = None
        """(rows, cols, K, nv) the states' velocities where the dataset has them (walked states)."""
        if data.get("qvel") is not None:
            qvel = torch.as_tensor(data["qvel"], dtype=torch.float32)
            self.qvel = torch.gather(qvel, 2, order[..., None].expand_as(qvel)).to(device)
        self.count = valid.sum(-1).to(device)
        # a cell with no stable state falls back to q_def standing at the cell's origin
        fb = fallback_qpos.to(device).expand(self.rows, self.cols, nq).clone()
        fb[..., :3] += cell_origins.to(device)
        self.fallback = fb
        self.device = device

    def sample(self, levels: torch.Tensor, types: torch.Tensor) -> torch.Tensor:
        return self.sample_state(levels, types)[0]

    def sample_state(self, levels: torch.Tensor, types: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(qpos, qvel) of one drawn state per world; qvel None when the dataset has none, zeros
        where a cell falls back to q_def."""
        count = self.count[levels, types]
        slot = torch.randint(2**62, levels.shape, device=self.device) % count.clamp(min=1)
        have = (count > 0)[:, None]
        qpos = torch.where(have, self.qpos[levels, types, slot], self.fallback[levels, types])
        if self.qvel is None:
            return qpos, None
        drawn = self.qvel[levels, types, slot]
        return qpos, torch.where(have, drawn, torch.zeros_like(drawn))

    @property
    def kept_fraction(self) -> float:
        return float(self.count.sum()) / float(self.rows * self.cols * self.k)
