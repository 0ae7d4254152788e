"""Reward manager: the weighted sum of reward terms, each scaled by the policy step dt.

Per-term episode sums are kept per world. When a world's episode ends, its sums (divided by
the episode's length in seconds) become that world's last finished episode; the log carries
the mean over worlds that finished at least one, so logging needs no host sync.
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager, masked_assign, masked_mean
from wbpose.managers.terms import RewardTermCfg


class RewardManager(Manager):
    def __init__(self, cfg: dict[str, RewardTermCfg], env):
        super().__init__(cfg, env)
        n, dev = env.num_envs, env.device
        self.weights = {name: float(t.cfg.weight) for name, t in self.terms.items()}
        self.dt_scaled = {name: bool(t.cfg.scale_by_dt) for name, t in self.terms.items()}
        self.episode_sums = {name: torch.zeros(n, device=dev) for name in self.terms}
        self.last_episode = {name: torch.zeros(n, device=dev) for name in self.terms}
        self.finished_once = torch.zeros(n, dtype=torch.bool, device=dev)
        self.reward_buf = torch.zeros(n, device=dev)
        self.step_values = {name: torch.zeros(n, device=dev) for name in self.terms}

    def compute(self, dt: float) -> torch.Tensor:
        self.reward_buf.zero_()
        for name, term in self.terms.items():
            weight = self.weights[name]
            if weight == 0.0:
                continue
            value = term(self.env) * (weight * dt if self.dt_scaled[name] else weight)
            self.step_values[name] = value
            self.reward_buf += value
            self.episode_sums[name] += value
        return self.reward_buf

    def reset(self, mask: torch.Tensor, episode_ended: bool = True) -> dict[str, torch.Tensor]:
        """Clear the sums of the worlds in ``mask``; unless this is the start-up reset (no
        episode ended), their sums first become the worlds' last finished episode."""
        super().reset(mask)
        if episode_ended:
            seconds = (self.env.episode_length_buf * self.env.step_dt).clamp(min=self.env.step_dt)
            self.finished_once |= mask
            for name in self.terms:
                masked_assign(self.last_episode[name], mask, self.episode_sums[name] / seconds)
        for name in self.terms:
            self.episode_sums[name].masked_fill_(mask, 0.0)
        return {}

    def log(self) -> dict[str, torch.Tensor]:
        return {f"Episode_Reward/{name}": masked_mean(v, self.finished_once) for name, v in self.last_episode.items()}
