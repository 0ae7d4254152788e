"""The paper's game-based terrain curriculum, and a curriculum on the tracking reward's kernel width."""

from __future__ import annotations

import math
from typing import Annotated

import torch

from wbpose.config import COMMAND, NON_NEGATIVE, POSITIVE, UNIT
from wbpose.envs.mdp.curriculum import TerrainLevelsBase


class TerrainLevels(TerrainLevelsBase):
    """Per episode: mean window position error < 20 cm and orientation error < 20 deg over its
    commands -> one level up at the reset; > 80 cm and > 120 deg -> one level down; past the
    top level -> a random level. Episodes that completed no command keep their level. The
    levels' bookkeeping (start levels, the move, checkpoints) is ``wbpose.envs.mdp.TerrainLevelsBase``."""

    def __init__(self, env, command: Annotated[str, COMMAND] = "ee_pose", up_position_m: Annotated[float, POSITIVE] = 0.20,
                 up_orientation_deg: Annotated[float, POSITIVE] = 20.0,
                 down_position_m: Annotated[float, POSITIVE] = 0.80,
                 down_orientation_deg: Annotated[float, POSITIVE] = 120.0,
                 max_init_level: Annotated[int, NON_NEGATIVE] = 4):
        self.command = command
        self.up = (up_position_m, math.radians(up_orientation_deg))
        self.down = (down_position_m, math.radians(down_orientation_deg))
        super().__init__(env, max_init_level)

    def __call__(self, env) -> torch.Tensor:
        pos, rot, count = env.command(self.command).episode_errors()
        done = count > 0
        up = done & (pos < self.up[0]) & (rot < self.up[1])
        down = done & (pos > self.down[0]) & (rot > self.down[1])
        return self.move(env, up, down)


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

    def __init__(self, env, reward: str = "keypoint_tracking", command: Annotated[str, COMMAND] = "ee_pose", start: float = 0.25,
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
