"""Event manager: startup events (once), reset events (worlds being reset), interval events.

An interval event fires per world: each world draws its next time from the term's range, and
the term is called with ``env.event_mask`` set to the worlds whose time came; terms write
through masks, so firing needs no host sync.
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager, Term, TermConfigError
from wbpose.managers.terms import EventTermCfg

MODES = ("startup", "reset", "interval")


class EventManager(Manager):
    def __init__(self, cfg: dict[str, EventTermCfg], env):
        for name, term in cfg.items():
            if term is None:
                continue
            if term.mode not in MODES:
                raise TermConfigError(f"event {name!r}: mode {term.mode!r} is not one of {', '.join(MODES)}")
            lo, hi = term.interval_range_s
            if term.mode == "interval" and not 0.0 < lo <= hi:
                raise TermConfigError(f"event {name!r}: interval_range_s must be [lo, hi] seconds with "
                                      f"0 < lo <= hi, got {[lo, hi]}")
        super().__init__(cfg, env)
        self.timers: dict[str, torch.Tensor] = {}
        for name, term in self.terms.items():
            if term.cfg.mode == "interval":
                self.timers[name] = self._draw(term, torch.ones(env.num_envs, dtype=torch.bool, device=env.device),
                                               torch.zeros(env.num_envs, device=env.device))

    def _draw(self, term: Term, mask: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        lo, hi = term.cfg.interval_range_s
        fresh = lo + (hi - lo) * torch.rand(current.shape, device=current.device)
        return torch.where(mask, fresh, current)

    def _terms(self, mode: str):
        return [t for t in self.terms.values() if t.cfg.mode == mode]

    def apply(self, mode: str, mask: torch.Tensor, dt: float = 0.0) -> None:
        if mode == "interval":
            for term in self._terms("interval"):
                timer = self.timers[term.name]
                timer -= dt
                fire = timer <= 0.0
                timer.copy_(self._draw(term, fire, timer))
                self.env.event_mask = fire & mask
                term(self.env)
            return
        self.env.event_mask = mask
        for term in self._terms(mode):
            term(self.env)

    def reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        super().reset(mask)
        for term in self._terms("interval"):
            self.timers[term.name].copy_(self._draw(term, mask, self.timers[term.name]))
        return {}
