"""Observation manager: named groups (policy, critic, ...) of concatenated terms.

Each term's value is clipped, scaled and, when the group's noise is on and the env is in
training mode, perturbed with uniform noise. ``layout`` names every slice of a group (what
the exported policy's metadata describes).
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Term
from wbpose.managers.terms import ObservationGroupCfg


class ObservationManager:
    def __init__(self, cfg: dict[str, ObservationGroupCfg], env):
        self.env = env
        self.groups = {g: {n: Term(n, t, env) for n, t in group.terms.items() if t is not None}
                       for g, group in cfg.items()}
        self.group_noise = {g: group.enable_noise for g, group in cfg.items()}
        self.enable_noise = True
        self.dims: dict[str, dict[str, int]] = {}

    def compute_group(self, group: str) -> torch.Tensor:
        parts = []
        noisy = self.enable_noise and self.group_noise[group]
        for term in self.groups[group].values():
            value = term(self.env)
            cfg = term.cfg
            if cfg.clip is not None:
                value = value.clamp(*cfg.clip)
            if cfg.scale != 1.0:
                value = value * cfg.scale
            if noisy and cfg.noise > 0.0:
                value = value + (2.0 * torch.rand_like(value) - 1.0) * cfg.noise
            parts.append(value)
        return torch.cat(parts, dim=-1)

    def compute(self) -> dict[str, torch.Tensor]:
        out = {g: self.compute_group(g) for g in self.groups}
        if not self.dims:
            for g in self.groups:
                self.dims[g] = {n: int(t(self.env).shape[-1]) for n, t in self.groups[g].items()}
        return out

    def layout(self, group: str) -> list[dict]:
        """name, slice, frame, units and noise of each term of a group, in order."""
        if not self.dims:
            self.compute()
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
