"""Reward manager: the weighted sum of reward terms, each scaled by the policy step dt.

Per-term episode sums are kept per world. When a world's episode ends, its sums (divided by
the episode's length in seconds) become that world's last finished episode; the log carries
the mean over worlds that finished at least one, so logging needs no host sync. It also carries
each term's peak: the largest |value x weight (x dt)| of any one world's step since the last
log (``Reward_peak/<term>``), which finds the single steps that dwarf a PPO batch. The env logs
every ``log_interval`` steps and rsl_rl averages what is logged within an iteration, so the
figure is the iteration's peak where the two are equal (24 and 24 by default).
"""

from __future__ import annotations

import math
import numbers

import torch

from wbpose.managers.base import Manager, TermConfigError, first_value, masked_assign, masked_mean
from wbpose.managers.terms import RewardTermCfg


class RewardManager(Manager):
    """Term values go into one (N, terms) buffer: weighting, the sum and the episode sums are
    then one op each, whatever the number of terms (the step is replayed as a CUDA graph where
    every small kernel costs about the same). The dicts are column views of the buffers."""

    def __init__(self, cfg: dict[str, RewardTermCfg], env):
        super().__init__(cfg, env)
        n, dev = env.num_envs, env.device
        for name, t in self.terms.items():  # a config built in Python skips the commands' bounds check
            w = t.cfg.weight
            if isinstance(w, bool) or not isinstance(w, numbers.Real) or not math.isfinite(w):  # numpy's too
                raise TermConfigError(f"reward term {name!r}: weight must be a finite number, got {w!r}")
        self.weights = {name: float(t.cfg.weight) for name, t in self.terms.items()}
        self.dt_scaled = {name: bool(t.cfg.scale_by_dt) for name, t in self.terms.items()}
        self.active = [name for name in self.terms if self.weights[name] != 0.0]
        cols = {name: j for j, name in enumerate(self.terms)}
        self._active_cols = torch.tensor([cols[name] for name in self.active], dtype=torch.long, device=dev)
        dt = env.step_dt
        self._scales = torch.tensor([self.weights[k] * (dt if self.dt_scaled[k] else 1.0) for k in self.active],
                                    device=dev)
        self._values = torch.zeros(n, len(self.terms), device=dev)
        self._sums = torch.zeros(n, len(self.terms), device=dev)
        self._last = torch.zeros(n, len(self.terms), device=dev)
        self.step_values = {name: self._values[:, j] for name, j in cols.items()}
        self.episode_sums = {name: self._sums[:, j] for name, j in cols.items()}
        self.last_episode = {name: self._last[:, j] for name, j in cols.items()}
        self.finished_once = torch.zeros(n, dtype=torch.bool, device=dev)
        self.reward_buf = torch.zeros(n, device=dev)
        self._peak = torch.zeros(len(self.active), device=dev)
        self._checked = False  # the terms' values, on the first compute (first_value)

    def compute(self, dt: float, void: torch.Tensor | None = None) -> torch.Tensor:
        """sum over terms of value x weight (x dt unless the term opts out); ``dt`` must be the
        env's step dt, which the scales were built with. Worlds in ``void`` (a diverged step)
        get 0 from every term, in the reward and in the episode sums alike."""
        if dt != self.env.step_dt:
            raise ValueError(f"RewardManager built for dt {self.env.step_dt}, called with {dt}")
        if not self.active:
            return self.reward_buf
        if self._checked:
            raw = torch.stack([self.terms[name](self.env) for name in self.active], dim=-1)
        else:  # one value per world from each term, checked once (eager, before the step's capture)
            n = self.env.num_envs
            raw = torch.stack([first_value(self.terms[name], self.env, f"reward term {name!r}",
                                           lambda v: isinstance(v, torch.Tensor) and tuple(v.shape) == (n,),
                                           f"shape ({n},): one value per world") for name in self.active], dim=-1)
            self._checked = True
        weighted = raw * self._scales
        if void is not None:
            weighted = torch.where(void[:, None], 0.0, weighted)
        torch.maximum(self._peak, weighted.abs().amax(0), out=self._peak)
        self._values[:, self._active_cols] = weighted
        torch.sum(weighted, dim=-1, out=self.reward_buf)
        self._sums += self._values
        return self.reward_buf

    def scale(self, name: str) -> torch.Tensor:
        """A one-element view of the scale applied to term ``name`` (weight x dt): a curriculum
        changes it in place, on the device (graph safe). Terms of weight 0 are never evaluated
        and have none."""
        if name not in self.active:
            why = "its weight is 0, so it is never evaluated" if name in self.terms else \
                f"no such term (terms: {sorted(self.terms)})"
            raise KeyError(f"reward term {name!r} has no scale to change: {why}")
        j = self.active.index(name)
        return self._scales[j:j + 1]

    def reset(self, mask: torch.Tensor, episode_ended: bool = True) -> dict[str, torch.Tensor]:
        """Clear the sums of the worlds in ``mask``; unless this is the start-up reset (no
        episode ended), their sums first become the worlds' last finished episode."""
        super().reset(mask)
        m = mask[:, None]
        if episode_ended:
            seconds = (self.env.episode_length_buf * self.env.step_dt).clamp(min=self.env.step_dt)
            self.finished_once |= mask
            masked_assign(self._last, m, self._sums / seconds[:, None])
        self._sums.masked_fill_(m, 0.0)
        return {}

    def log(self) -> dict[str, torch.Tensor]:
        """The episode means, and the terms' peaks since the last call (which restarts them)."""
        log = {f"Episode_Reward/{name}": masked_mean(v, self.finished_once) for name, v in self.last_episode.items()}
        log.update({f"Reward_peak/{name}": self._peak[j].clone() for j, name in enumerate(self.active)})
        self._peak.zero_()
        return log
