"""Curriculum terms' shared machinery: the game-based terrain curriculum's level bookkeeping.

``TerrainLevelsBase`` holds each world's difficulty level (``env.terrain_levels``, the row of its
terrain cell), moves it one level up or down at the world's reset by a rule a task supplies, sends
worlds past the top level to a random level (legged_gym's rule: the curriculum keeps visiting
every level once the hardest is solved), and keeps the levels in checkpoints. A task's curriculum
derives from it and decides ``up`` / ``down`` from its own command's figures.
"""

from __future__ import annotations

import warnings
from typing import Annotated

import torch

from wbpose.config import NON_NEGATIVE

__all__ = ["TerrainLevelsBase"]


class TerrainLevelsBase:
    """Start levels U{0..max_init_level}; ``move(up, down)`` on the worlds of ``env.curriculum_mask``."""

    def __init__(self, env, max_init_level: Annotated[int, NON_NEGATIVE] = 4):
        self.levels = env.terrain_levels
        self.num_levels = int(env.terrain_origins.shape[0])
        self.types, self.num_types = env.terrain_types, int(env.terrain_origins.shape[1])
        top = min(max_init_level, self.num_levels - 1)
        self.levels.copy_(torch.randint(0, top + 1, self.levels.shape, device=self.levels.device))

    def move(self, env, up: torch.Tensor, down: torch.Tensor) -> torch.Tensor:
        """One level up where ``up``, one down where ``down`` (and not up), for the worlds being
        reset; returns the mean level (the logged value). Tensor ops only: no host sync."""
        new = (self.levels + up.long() - (down & ~up).long()).clamp(min=0)
        beyond = new >= self.num_levels
        new = torch.where(beyond, torch.randint_like(new, 0, self.num_levels), new)
        self.levels.copy_(torch.where(env.curriculum_mask, new, self.levels))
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
