"""The paper's game-based terrain curriculum."""

from __future__ import annotations

import math

import torch


class TerrainLevels:
    """Per episode: mean window position error < 20 cm and orientation error < 20 deg over its
    commands -> one level up at the reset; > 80 cm and > 120 deg -> one level down; past the
    top level -> a random level. Episodes that completed no command keep their level."""

    def __init__(self, env, command: str = "ee_pose", up_position_m: float = 0.20, up_orientation_deg: float = 20.0,
                 down_position_m: float = 0.80, down_orientation_deg: float = 120.0, max_init_level: int = 4):
        self.command = command
        self.up = (up_position_m, math.radians(up_orientation_deg))
        self.down = (down_position_m, math.radians(down_orientation_deg))
        self.levels = env.terrain_levels
        self.num_levels = int(env.terrain_origins.shape[0])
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
