"""Curriculum manager: terms run on the worlds being reset; each returns a value to log."""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager
from wbpose.managers.terms import CurriculumTermCfg


class CurriculumManager(Manager):
    def __init__(self, cfg: dict[str, CurriculumTermCfg], env):
        super().__init__(cfg, env)

    def compute(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """Update curricula for the worlds in ``mask`` (called before they are reset)."""
        self.env.curriculum_mask = mask
        log = {}
        for name, term in self.terms.items():
            value = term(self.env)
            if value is not None:
                log[f"Curriculum/{name}"] = value
        return log

    def state_dict(self) -> dict:
        return {name: t.instance.state_dict() for name, t in self.terms.items()
                if hasattr(t.instance, "state_dict")}

    def load_state_dict(self, state: dict) -> None:
        for name, value in state.items():
            if name in self.terms and hasattr(self.terms[name].instance, "load_state_dict"):
                self.terms[name].instance.load_state_dict(value)
