"""Termination terms: the episode's time-out (not a failure) and contacts of the robot's
watched geoms (its RobotCfg's base and knee geoms) with the ground."""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import FINITE

__all__ = ["base_contact", "knee_contact", "time_out"]


def time_out(env) -> torch.Tensor:
    return env.episode_length_buf >= env.max_episode_length


def base_contact(env, threshold: Annotated[float, FINITE] = 1.0) -> torch.Tensor:
    """A base geom pressed against the ground by more than ``threshold`` N."""
    return (env.state.base_forces_w.norm(dim=-1) > threshold).any(dim=-1)


def knee_contact(env, threshold: Annotated[float, FINITE] = 1.0) -> torch.Tensor:
    """A knee geom pressed against the ground by more than ``threshold`` N."""
    return (env.state.knee_forces_w.norm(dim=-1) > threshold).any(dim=-1)
