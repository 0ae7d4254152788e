"""Termination terms: time-out (not a failure), base contact, knee contact."""

from __future__ import annotations

import torch


def time_out(env) -> torch.Tensor:
    return env.episode_length_buf >= env.max_episode_length


def base_contact(env, threshold: float = 1.0) -> torch.Tensor:
    return (env.state.base_forces_w.norm(dim=-1) > threshold).any(dim=-1)


def knee_contact(env, threshold: float = 1.0) -> torch.Tensor:
    return (env.state.knee_forces_w.norm(dim=-1) > threshold).any(dim=-1)
