"""Reward terms of the locomotion task: velocity tracking, the base's unwanted motion, the feet's
air time, undesired contacts and the base's orientation. The joint penalties (torque,
acceleration, action rate) are the generic ones of ``wbpose.envs.mdp.rewards``.

Each returns the un-weighted value per world; the reward manager multiplies by the term's weight
and the policy step dt. The forms are legged_gym's and Isaac Lab's velocity task's.
"""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COMMAND, FINITE, POSITIVE
from wbpose.managers.base import masked_assign


def track_lin_vel_xy_exp(env, command: Annotated[str, COMMAND] = "base_velocity", std: Annotated[float, POSITIVE] = 0.5) -> torch.Tensor:
    """exp(-|v*_xy - v_xy|^2 / std^2), base frame: 1 at zero error."""
    cmd = env.command(command).command
    err = (cmd[:, :2] - env.state.base_lin_vel_b[:, :2]).square().sum(-1)
    return torch.exp(-err / std**2)


def track_ang_vel_z_exp(env, command: Annotated[str, COMMAND] = "base_velocity", std: Annotated[float, POSITIVE] = 0.5) -> torch.Tensor:
    """exp(-(w*_z - w_z)^2 / std^2), base frame: 1 at zero error."""
    cmd = env.command(command).command
    return torch.exp(-(cmd[:, 2] - env.state.base_ang_vel_b[:, 2]).square() / std**2)


def lin_vel_z_l2(env) -> torch.Tensor:
    """The base's vertical velocity squared (base frame)."""
    return env.state.base_lin_vel_b[:, 2].square()


def ang_vel_xy_l2(env) -> torch.Tensor:
    """The base's roll and pitch rates squared (base frame)."""
    return env.state.base_ang_vel_b[:, :2].square().sum(-1)


def flat_orientation_l2(env) -> torch.Tensor:
    """The xy part of gravity in the base frame squared: 0 with the base level."""
    return env.state.projected_gravity_b[:, :2].square().sum(-1)


def undesired_contacts(env, threshold: Annotated[float, FINITE] = 1.0, base: bool = True,
                       thighs: bool = True) -> torch.Tensor:
    """How many of the watched geoms (the base's, the thighs' = the RobotCfg's knee geoms) press on
    the ground by more than ``threshold`` N."""
    s = env.state
    count = torch.zeros(env.num_envs, device=env.device)
    if base:
        count = count + (s.base_forces_w.norm(dim=-1) > threshold).sum(-1)
    if thighs:
        count = count + (s.knee_forces_w.norm(dim=-1) > threshold).sum(-1)
    return count


class FeetAirTime:
    """sum over the feet of (t_air - threshold) at each touchdown (legged_gym's feet_air_time):
    a swing longer than ``threshold`` s earns, a shorter one costs, so the policy lifts its feet
    in steps of a useful length instead of shuffling. Paid only while the commanded planar speed
    is above ``min_command`` m/s (standing still earns nothing for stepping). A foot is in contact
    while its ground force exceeds ``contact_force`` N; the air time counts policy steps."""

    def __init__(self, env, command: Annotated[str, COMMAND] = "base_velocity", threshold: Annotated[float, POSITIVE] = 0.5,
                 contact_force: Annotated[float, FINITE] = 1.0, min_command: Annotated[float, FINITE] = 0.1):
        self.command, self.threshold = command, threshold
        self.contact_force, self.min_command = contact_force, min_command
        self.dt = env.step_dt
        feet = len(env.robot.foot_geoms)
        self.air_time = torch.zeros(env.num_envs, feet, device=env.device)
        self.in_contact = torch.ones(env.num_envs, feet, dtype=torch.bool, device=env.device)

    def __call__(self, env) -> torch.Tensor:
        contact = env.state.foot_forces_w.norm(dim=-1) > self.contact_force
        first = contact & ~self.in_contact
        # the air time of a foot that touches down now includes this step's flight
        air = self.air_time + self.dt
        value = ((air - self.threshold) * first.float()).sum(-1)
        self.air_time.copy_(torch.where(contact, torch.zeros_like(air), air))
        self.in_contact.copy_(contact)
        moving = env.command(self.command).command[:, :2].norm(dim=-1) > self.min_command
        return value * moving.float()

    def reset(self, mask: torch.Tensor) -> None:
        masked_assign(self.air_time, mask, torch.zeros_like(self.air_time))
        masked_assign(self.in_contact, mask, torch.ones_like(self.in_contact))
