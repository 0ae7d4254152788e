"""Curriculum manager: terms run on the worlds being reset; each returns a value to log. And
``RewardWeightRamp``, a curriculum term any task can use."""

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


class RewardWeightRamp:
    """Ramps one reward term's weight linearly from ``start`` x its configured weight to the full
    weight between env steps ``begin_steps`` and ``end_steps`` (steps of every world at once, 24
    per PPO iteration with rsl_rl's defaults): e.g. a penalty brought in once the task is learnt
    (``start=0.1``). The step count and the weight live on the device, so the term is safe inside
    the env's CUDA graph; the count is saved in checkpoints and resumes with them. Logs the
    current factor.
    """

    def __init__(self, env, reward: str, start: float = 0.0, begin_steps: int = 0, end_steps: int = 24_000):
        if end_steps <= begin_steps or begin_steps < 0:
            raise ValueError(f"need 0 <= begin_steps < end_steps, got {begin_steps}, {end_steps}")
        self.scale = env.reward_manager.scale(reward)
        self.full = self.scale.clone()
        self.start, self.begin, self.span = float(start), float(begin_steps), float(end_steps - begin_steps)
        self.steps = torch.zeros(1, device=self.scale.device)
        self.factor = torch.full((1,), self.start, device=self.scale.device)
        self.scale.copy_(self.full * self.factor)

    def __call__(self, env) -> torch.Tensor:
        # called once per env step (with the mask of the worlds being reset)
        self.steps += 1.0
        progress = ((self.steps - self.begin) / self.span).clamp_(0.0, 1.0)
        self.factor.copy_(progress.mul_(1.0 - self.start).add_(self.start))
        torch.mul(self.full, self.factor, out=self.scale)
        return self.factor[0]

    def state_dict(self) -> dict:
        return {"steps": self.steps.detach().cpu().clone()}

    def load_state_dict(self, state: dict) -> None:
        if "steps" in state:
            self.steps.copy_(state["steps"].to(self.steps.device))
