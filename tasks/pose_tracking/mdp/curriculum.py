"""The paper's game-based terrain curriculum, and a curriculum on the tracking reward's kernel width."""

from __future__ import annotations

import math
import warnings

from typing import Annotated

import torch

from wbpose.config import NON_NEGATIVE, POSITIVE, UNIT


class TerrainLevels:
    """Per episode: mean window position error < 20 cm and orientation error < 20 deg over its
    commands -> one level up at the reset; > 80 cm and > 120 deg -> one level down; past the
    top level -> a random level. Episodes that completed no command keep their level."""

    def __init__(self, env, command: str = "ee_pose", up_position_m: Annotated[float, POSITIVE] = 0.20,
                 up_orientation_deg: Annotated[float, POSITIVE] = 20.0,
                 down_position_m: Annotated[float, POSITIVE] = 0.80,
                 down_orientation_deg: Annotated[float, POSITIVE] = 120.0,
                 max_init_level: Annotated[int, NON_NEGATIVE] = 4):
        self.command = command
        self.up = (up_position_m, math.radians(up_orientation_deg))
        self.down = (down_position_m, math.radians(down_orientation_deg))
        self.levels = env.terrain_levels
        self.num_levels = int(env.terrain_origins.shape[0])
        self.types, self.num_types = env.terrain_types, int(env.terrain_origins.shape[1])
        top = min(max_init_level, self.num_levels - 1)
        self.levels.copy_(torch.randint(0, top + 1, self.levels.shape, device=self.levels.device))

    def __call__(self, env) -> torch.Tensor:
        mask = env.curriculum_mask
        pos, rot, count = env.command(self.command).episode_errors()
        done = count > 0
        up = done & (pos < self.up[0]) & (rot < self.up[1])
        down = done & (pos > self.down[0]) & (rot > self.down[1])
        new = (self.levels + up.long() - down.long()).clamp(min=0)
        beyond = new >= self.num_levels
        new = torch.where(beyond, torch.randint_like(new, 0, self.num_levels), new)
        self.levels.copy_(torch.where(mask, new, self.levels))
        return self.levels.float().mean()

    def state_dict(self) -> dict:
        return {"levels": self.levels.detach().cpu().clone()}

    def load_state_dict(self, state: dict) -> None:
        levels = state["levels"].to(self.levels.device)
        if levels.shape == self.levels.shape:
            self.levels.copy_(levels)
            return
        # another env count (a 4096-env GPU run resumed with 1024 on the CPU, or with 8192): each
        # env takes the level of a random checkpoint env of its own terrain type (env i has type
        # i % columns in both runs, env.py), so the curriculum goes on where it was instead of
        # starting over; a type the checkpoint lacks draws from all of it. Once, at load: a loop is fine.
        warnings.warn(f"terrain levels: the checkpoint holds {levels.shape[0]} envs, this run has "
                      f"{self.levels.shape[0]}; each env takes the level of a random checkpoint env "
                      f"of its terrain type")
        saved = levels.clamp(0, self.num_levels - 1)
        saved_types = torch.arange(saved.shape[0], device=saved.device) % self.num_types
        for t in range(self.num_types):
            mine = self.types == t
            pool = saved[saved_types == t]
            pool = pool if len(pool) else saved
            self.levels[mine] = pool[torch.randint(len(pool), (int(mine.sum()),), device=saved.device)]


class TrackingStd:
    """Narrows the tracking reward's kernel as the policy's own errors fall.

    ``exp(-d / 0.05)`` is ~0 beyond ~0.2 m, so a policy that does not yet reach gets no gradient
    from it. Here its std starts at ``start`` and follows ``ratio`` x the mean window position
    error of the episodes that end (smoothed by ``rate`` per reset step with a finished episode),
    clamped to [``final``, ``start``]: the kernel is as wide as the current errors and reaches
    the paper's width once they are about ``final / ratio``. The std is one device tensor the
    reward term reads, updated in place (no host sync; graph safe). ``start == final`` is the
    paper's fixed kernel.
    """

    def __init__(self, env, reward: str = "keypoint_tracking", command: str = "ee_pose", start: float = 0.25,
                 final: float = 0.05, ratio: Annotated[float, POSITIVE] = 0.5, rate: Annotated[float, UNIT] = 0.05):
        if not 0.0 < final <= start:
            raise ValueError(f"need 0 < final <= start, got final={final}, start={start}")
        if reward not in env.reward_manager.terms:
            raise KeyError(f"no reward term '{reward}' (terms: {sorted(env.reward_manager.terms)})")
        self.command, self.final, self.start, self.ratio, self.rate = command, final, start, ratio, rate
        self.std = torch.full((1,), float(start), device=env.device)
        env.reward_manager.terms[reward].set_param("std", self.std)

    def __call__(self, env) -> torch.Tensor:
        pos, _, count = env.command(self.command).episode_errors()
        done = (env.curriculum_mask & (count > 0)).float()
        n = done.sum()
        mean_error = (pos * done).sum() / n.clamp(min=1.0)
        target = (self.ratio * mean_error).clamp(self.final, self.start)
        self.std.lerp_(target, self.rate * (n > 0).float())
        return self.std[0]

    def state_dict(self) -> dict:
        return {"std": self.std.detach().cpu().clone()}

    def load_state_dict(self, state: dict) -> None:
        if "std" in state:
            self.std.copy_(state["std"].to(self.std.device))
