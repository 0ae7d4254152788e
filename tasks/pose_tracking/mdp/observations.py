"""Observation terms of the keypoint command; the robot's own (base, joints, last action,
contacts, payload) are the generic ones of ``wbpose.envs.mdp.observations``, importable from
here too (the names a run's params/env.yaml may hold)."""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COMMAND
from wbpose.envs.mdp.observations import (  # noqa: F401
    base_ang_vel,
    base_lin_vel,
    ee_added_mass,
    foot_contact_forces,
    joint_pos_rel,
    joint_vel,
    last_action,
    projected_gravity,
)


def keypoint_error(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """Target minus current keypoint positions in the base frame, m, (N, 9)."""
    return env.command(command).keypoint_error_b


def command_phase(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """Privileged (critic): time since the command was drawn over its duration, in [0, 1], (N, 1).
    The tracking reward pays only in its last T_r seconds: without the phase the critic cannot
    tell whether the next seconds pay."""
    cmd = env.command(command)
    return (cmd.time_in_command / cmd.resampling_time_s)[:, None]


def keypoint_best_dist(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """Privileged (critic): each keypoint's closest distance so far in this command, m, (N, 3):
    the state behind the progress reward, which pays only for beating it."""
    return env.command(command).best_dist


def pose_error(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """The command in its representation (``KeypointPoseCommand.command_b``): position difference
    in the base frame, then the rotation difference, (N, 7 | 6 | 9)."""
    return env.command(command).command_b


def pose_best_error(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """Privileged (critic): the smallest position (m) and orientation (rad) errors so far in this
    command, (N, 2): the state behind ``pose_progress``."""
    return env.command(command).best_pose_error
