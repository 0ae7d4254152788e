"""Reward terms of the pose-tracking task (Portela et al. 2025, Sec. IV-C) on the keypoint
command; the task's other rewards are the generic ones of ``wbpose.envs.mdp.rewards``,
importable from here too (the names a run's params/env.yaml may hold).

Each returns the un-weighted value per world; the reward manager multiplies by the term's
weight and the policy step dt.
"""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COMMAND, POSITIVE
from wbpose.envs.mdp.rewards import (  # noqa: F401
    JointAccStepL2,
    action_rate_l2,
    feet_contact_force,
    initial_leg_joints,
    joint_acc_l2,
    joint_torque_l2,
    target_beyond_limits_l1,
    terminated,
)


def keypoint_tracking(env, command: Annotated[str, COMMAND] = "ee_pose", std: Annotated[float, POSITIVE] = 0.05) -> torch.Tensor:
    """(1/T_r) sum_k exp(-|p_k - p*_k| / std), only in the last T_r seconds of a command."""
    cmd = env.command(command)
    value = torch.exp(-cmd.keypoint_dist / std).sum(-1) / cmd.reward_window_s
    return value * cmd.in_window.float()


def keypoint_progress(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """(1/3) sum over keypoints of how much closer than ever before in this command."""
    return env.command(command).progress


def pose_tracking(env, command: Annotated[str, COMMAND] = "ee_pose", std: Annotated[float, POSITIVE] = 0.15) -> torch.Tensor:
    """(1/T_r) exp(-(|p - p*| + angle(q q*^-1)) / std), only in the last T_r seconds of a command:
    the paper's tracking term for the separate-error representations (metres plus radians)."""
    cmd = env.command(command)
    value = torch.exp(-(cmd.pos_error + cmd.rot_error) / std) / cmd.reward_window_s
    return value * cmd.in_window.float()


def pose_progress(env, command: Annotated[str, COMMAND] = "ee_pose") -> torch.Tensor:
    """The gain in position (m) plus orientation (rad) error, in a step where both fall below
    their best of the command (else 0)."""
    return env.command(command).pose_progress
