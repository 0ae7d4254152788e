"""Observation terms of the velocity command; the robot's own are the generic ones."""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COMMAND


def velocity_command(env, command: Annotated[str, COMMAND] = "base_velocity") -> torch.Tensor:
    """The commanded v_x, v_y (base frame, m/s) and yaw rate (rad/s), (N, 3)."""
    return env.command(command).command
