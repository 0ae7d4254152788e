"""legged_gym's game-inspired terrain curriculum on the distance walked."""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COMMAND, NON_NEGATIVE, POSITIVE
from wbpose.envs.mdp.curriculum import TerrainLevelsBase


class TerrainLevelsVel(TerrainLevelsBase):
    """At each world's reset: walked farther from its cell's centre than ``up_share`` x the cell
    side -> one level up; less than ``down_share`` x the distance its command asks for over a
    whole episode (|v*_xy| x episode length) -> one level down; past the top level -> a random
    level (legged_gym: half the cell side up, half the commanded distance down)."""

    def __init__(self, env, command: Annotated[str, COMMAND] = "base_velocity", up_share: Annotated[float, POSITIVE] = 0.5,
                 down_share: Annotated[float, POSITIVE] = 0.5, max_init_level: Annotated[int, NON_NEGATIVE] = 5):
        if env.terrain is None:
            raise ValueError("TerrainLevelsVel needs a terrain (env.scene.terrain)")
        self.command = command
        self.up_distance = up_share * float(env.terrain.cfg.cell_size)
        self.down_share = down_share
        self.episode_s = env.max_episode_length * env.step_dt
        super().__init__(env, max_init_level)

    def __call__(self, env) -> torch.Tensor:
        walked = (env.state.base_pos_w[:, :2] - env.env_origins[:, :2]).norm(dim=-1)
        asked = env.command(self.command).command[:, :2].norm(dim=-1) * self.episode_s * self.down_share
        up = walked > self.up_distance
        down = walked < asked
        return self.move(env, up, down)
