"""Observation terms: each reads the robot state or a manager, computed once per step."""

from __future__ import annotations

import torch


def projected_gravity(env) -> torch.Tensor:
    return env.state.projected_gravity_b


def base_lin_vel(env) -> torch.Tensor:
    return env.state.base_lin_vel_b


def base_ang_vel(env) -> torch.Tensor:
    return env.state.base_ang_vel_b


def joint_pos_rel(env) -> torch.Tensor:
    """Joint angles relative to q_def, robot joint order."""
    return env.state.joint_pos - env.state.default_joint_pos


def joint_vel(env) -> torch.Tensor:
    return env.state.joint_vel


def last_action(env) -> torch.Tensor:
    return env.action_manager.action


def keypoint_error(env, command: str = "ee_pose") -> torch.Tensor:
    return env.command(command).keypoint_error_b


def command_phase(env, command: str = "ee_pose") -> torch.Tensor:
    """Privileged (critic): time since the command was drawn over its duration, in [0, 1], (N, 1).
    The tracking reward pays only in its last T_r seconds: without the phase the critic cannot
    tell whether the next seconds pay."""
    cmd = env.command(command)
    return (cmd.time_in_command / cmd.resampling_time_s)[:, None]


def keypoint_best_dist(env, command: str = "ee_pose") -> torch.Tensor:
    """Privileged (critic): each keypoint's closest distance so far in this command, m, (N, 3):
    the state behind the progress reward, which pays only for beating it."""
    return env.command(command).best_dist


def foot_contact_forces(env) -> torch.Tensor:
    """Privileged (critic): net ground force on each foot, world frame, (N, 12)."""
    return env.state.foot_forces_w.reshape(env.num_envs, -1)


def ee_added_mass(env) -> torch.Tensor:
    """Privileged (critic): the payload added to the end-effector at start-up, kg, (N, 1)."""
    added = getattr(env, "ee_added_mass", None)
    if added is None:
        return torch.zeros(env.num_envs, 1, device=env.device)
    return added[:, None]
