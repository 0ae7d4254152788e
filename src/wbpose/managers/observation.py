"""Observation manager: named groups (policy, critic, ...) of concatenated terms.

Each term's value is clipped, scaled and, when the group's noise is on and the env is in
training mode, perturbed with uniform noise. ``layout`` names every slice of a group (what
the exported policy's metadata describes).
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Term, first_value
from wbpose.managers.terms import ObservationGroupCfg


class ObservationManager:
    def __init__(self, cfg: dict[str, ObservationGroupCfg], env):
        self.env = env
        self.groups = {g: {n: Term(n, t, env) for n, t in group.terms.items() if t is not None}
                       for g, group in cfg.items()}
        # terms with equal keys give equal values within a step: computed once for all groups
        self._keys = {(g, n): self._key(t) for g, terms in self.groups.items() for n, t in terms.items()}
        self.group_noise = {g: group.enable_noise for g, group in cfg.items()}
        # a tensor, not a Python flag: a captured CUDA graph reads it at every replay
        self._noise_gain = torch.ones((), device=env.device)
        self.dims: dict[str, dict[str, int]] = {}
        self._noise_width: dict[str, torch.Tensor] = {}
        self._noisy: dict[str, bool] = {}

    @property
    def enable_noise(self) -> bool:
        return bool(self._noise_gain)

    @enable_noise.setter
    def enable_noise(self, on: bool) -> None:
        self._noise_gain.fill_(1.0 if on else 0.0)

    @staticmethod
    def _key(term: Term):
        """Function terms with equal function and parameters give equal values within a step."""
        if term.instance is not None:
            return None
        try:
            return term.cfg.func, tuple(sorted((k, repr(v)) for k, v in term.cfg.params.items()))
        except TypeError:
            return None

    def compute_group(self, group: str, cache: dict | None = None) -> torch.Tensor:
        """The group's terms, clipped and scaled, concatenated; then the group's noise in one op
        (a per-column half-width vector, built on the first call)."""
        parts = []
        cache = {} if cache is None else cache
        first = group not in self.dims  # eager: the env resets before it captures its step
        for name, term in self.groups[group].items():
            key = self._keys[(group, name)]
            value = cache.get(key) if key is not None else None
            if first:  # a row of values per world from each term, checked once, before the concatenation
                value = self._first_value(group, name, term, value)
            elif value is None:
                value = term(self.env)
            if key is not None and key not in cache:
                cache[key] = value
            cfg = term.cfg
            if cfg.clip is not None:
                value = value.clamp(*cfg.clip)
            if cfg.scale != 1.0:
                value = value * cfg.scale
            parts.append(value)
        if group not in self.dims:
            self.dims[group] = {n: int(p.shape[-1]) for n, p in zip(self.groups[group], parts)}
            widths = [torch.full((d,), float(t.cfg.noise)) for t, d in zip(self.groups[group].values(),
                                                                          self.dims[group].values())]
            self._noise_width[group] = torch.cat(widths).to(self.env.device) if widths else torch.zeros(0)
            self._noisy[group] = self.group_noise[group] and any(t.cfg.noise > 0 for t in self.groups[group].values())
        out = torch.cat(parts, dim=-1)
        if self._noisy[group]:  # a host flag: no sync
            out = out + (2.0 * torch.rand_like(out) - 1.0) * (self._noise_width[group] * self._noise_gain)
        return out

    def _first_value(self, group: str, name: str, term: Term, value: torch.Tensor | None) -> torch.Tensor:
        n = self.env.num_envs
        return first_value(term, self.env, f"observation term {name!r} of group {group!r}",
                           lambda v: isinstance(v, torch.Tensor) and v.dim() == 2 and v.shape[0] == n,
                           f"shape ({n}, d): d values per world", value)

    def compute(self) -> dict[str, torch.Tensor]:
        cache: dict = {}  # terms shared by groups (the critic's copy of the policy terms) run once
        return {g: self.compute_group(g, cache) for g in self.groups}

    def layout(self, group: str) -> list[dict]:
        """name, slice, frame, units and noise of each term of a group, in order."""
        if group not in self.dims:
            self.compute_group(group)
        rows, start = [], 0
        for name, term in self.groups[group].items():
            dim = self.dims[group][name]
            rows.append({"name": name, "slice": [start, start + dim], "frame": term.cfg.frame,
                         "units": term.cfg.units, "scale": term.cfg.scale, "noise": term.cfg.noise})
            start += dim
        return rows

    def reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        for group in self.groups.values():
            for term in group.values():
                term.reset(mask)
        return {}
