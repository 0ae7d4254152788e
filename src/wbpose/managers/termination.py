"""Termination manager: failures and time-outs, kept apart (a time-out is bootstrapped)."""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager, first_value, masked_assign, masked_mean
from wbpose.managers.terms import TerminationTermCfg


class TerminationManager(Manager):
    def __init__(self, cfg: dict[str, TerminationTermCfg], env):
        super().__init__(cfg, env)
        n, dev = env.num_envs, env.device
        self.term_dones = {name: torch.zeros(n, dtype=torch.bool, device=dev) for name in self.terms}
        self.terminated = torch.zeros(n, dtype=torch.bool, device=dev)
        self.time_outs = torch.zeros(n, dtype=torch.bool, device=dev)
        # which term ended each world's last finished episode, for the log
        self.last_cause = {name: torch.zeros(n, dtype=torch.bool, device=dev) for name in self.terms}
        self.finished_once = torch.zeros(n, dtype=torch.bool, device=dev)
        self._checked = False  # the terms' values, on the first compute (first_value)

    def compute(self) -> torch.Tensor:
        self.terminated.zero_()
        self.time_outs.zero_()
        for name, term in self.terms.items():
            done = term(self.env) if self._checked else self._first_value(name, term)
            self.term_dones[name] = done
            if term.cfg.time_out:
                self.time_outs |= done
            else:
                self.terminated |= done
        self._checked = True
        return self.terminated | self.time_outs

    def _first_value(self, name: str, term) -> torch.Tensor:
        """A flag per world, checked once (eager, before the step's capture): a float term is
        refused, not cast, since which of its values mean done is the term's to say."""
        n = self.env.num_envs
        return first_value(term, self.env, f"termination term {name!r}",
                           lambda v: isinstance(v, torch.Tensor) and v.dtype == torch.bool and tuple(v.shape) == (n,),
                           f"a bool tensor of shape ({n},): one flag per world")

    def failure_causes(self, worlds: torch.Tensor) -> list[str]:
        """For each of ``worlds`` (indices), the failure terms that ended its last episode, joined
        by "+" ("unstable" for none: the world diverged, ``SimCfg.max_speed``); reads the device."""
        names = [name for name, term in self.terms.items() if not term.cfg.time_out]
        if not names or len(worlds) == 0:
            return ["unstable"] * len(worlds)
        hits = torch.stack([self.last_cause[n][worlds] for n in names], dim=-1).tolist()
        return ["+".join(n for n, hit in zip(names, row) if hit) or "unstable" for row in hits]

    @property
    def dones(self) -> torch.Tensor:
        return self.terminated | self.time_outs

    def reset(self, mask: torch.Tensor, episode_ended: bool = True) -> dict[str, torch.Tensor]:
        super().reset(mask)
        if not episode_ended:  # the start-up reset: nothing terminated
            return {}
        self.finished_once |= mask
        for name in self.terms:
            masked_assign(self.last_cause[name], mask, self.term_dones[name])
        return {}

    def log(self) -> dict[str, torch.Tensor]:
        return {f"Episode_Termination/{name}": masked_mean(v.float(), self.finished_once)
                for name, v in self.last_cause.items()}
