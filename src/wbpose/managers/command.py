"""Command manager: commands that are resampled on a timer and when their world resets.

A command term is a class built as ``cls(env, **params)`` with
- ``update(dt)``: advance its timer and compute what rewards and observations read this step;
  sets ``ended`` (bool per world) where the command's time is up;
- ``resample(mask)``: draw new commands for the worlds in ``mask``;
- ``log()``: scalars for the training log (means over worlds, no host sync).
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager
from wbpose.managers.terms import CommandTermCfg


class CommandManager(Manager):
    def __init__(self, cfg: dict[str, CommandTermCfg], env):
        super().__init__(cfg, env)

    def term(self, name: str):
        return self.terms[name].instance

    @property
    def primary(self):
        """The first command term (the task's command), or None when there is none."""
        return next((t.instance for t in self.terms.values()), None)

    def update(self, dt: float) -> None:
        for t in self.terms.values():
            t.instance.update(dt)

    def resample(self, reset_mask: torch.Tensor) -> None:
        """New commands where the world was reset or the current command's time is up."""
        for t in self.terms.values():
            inst = t.instance
            inst.resample(reset_mask | inst.ended)

    def log(self) -> dict[str, torch.Tensor]:
        out = {}
        for t in self.terms.values():
            out.update(t.instance.log())
        return out
