"""Reward and penalty terms on the robot itself: contact forces, joint effort and motion, the
action's rate and the PD targets' limits, failures.

Each returns the un-weighted value per world; the reward manager multiplies by the term's
weight (negative for a penalty) and the policy step dt.
"""

from __future__ import annotations

from typing import Annotated

import torch

from wbpose.config import COUNT, FINITE, JOINTS, POSITIVE, Bound
from wbpose.managers.base import joint_indices, masked_assign

__all__ = [
    "JointAccStepL2", "JointPosLimits", "JointTorqueLimits", "JointVelL2", "action_rate_l2", "arm_body_contact", "feet_contact_force",
    "initial_leg_joints", "joint_acc_l2", "joint_torque_l2", "target_beyond_limits_l1", "terminated",
]


def feet_contact_force(env, threshold: Annotated[float, FINITE] = 1.0,
                       max_force: Annotated[float, POSITIVE] | None = None) -> torch.Tensor:
    """sum_i max(F_i - threshold, 0) over the feet, only while all feet touch the ground.

    ``max_force`` (N per foot; None: no cap) caps each foot's force first, so that a
    contact-solver spike of a single step (hundreds of kN) pays no more than a firm stance."""
    force = env.state.foot_forces_w.norm(dim=-1)
    all_down = (force > threshold).all(dim=-1)
    if max_force is not None:
        force = force.clamp(max=max_force)
    return (force - threshold).clamp(min=0.0).sum(-1) * all_down.float()


def initial_leg_joints(env, std: Annotated[float, POSITIVE] = 0.05,
                       num_leg_joints: Annotated[int, COUNT] | None = None) -> torch.Tensor:
    """sum over the leg joints of exp(-|q_init - q| / std), q_init the angles at reset.

    The leg joints come first in a RobotCfg's joint order; ``num_leg_joints`` None: as many as
    the robot's ``leg_joint_names``."""
    n = len(env.robot.leg_joint_names) if num_leg_joints is None else num_leg_joints
    diff = (env.reset_joint_pos - env.state.joint_pos)[:, :n].abs()
    return torch.exp(-diff / std).sum(-1)


def joint_torque_l2(env) -> torch.Tensor:
    return env.state.joint_torque.square().sum(-1)


def joint_acc_l2(env) -> torch.Tensor:
    """||qacc||^2 with MuJoCo's qacc at the step's last physics substep (Isaac Lab's figure is
    per physics step too)."""
    return env.state.joint_acc.square().sum(-1)


class JointAccStepL2:
    """||(qdot_t - qdot_{t-1}) / step dt||^2: the joints' velocity change over the whole policy
    step (legged_gym's joint acceleration), which leaves out what happens inside the step; from
    the reset velocity on an episode's first step. In place of joint_acc_l2:
    ``env.rewards.joint_acc.func=wbpose.envs.mdp.rewards:JointAccStepL2``."""

    def __init__(self, env):
        self._env, self._inv_dt = env, 1.0 / env.step_dt
        self._prev = env.state.joint_vel.clone()

    def __call__(self, env) -> torch.Tensor:
        vel = env.state.joint_vel
        value = ((vel - self._prev) * self._inv_dt).square().sum(-1)
        self._prev.copy_(vel)
        return value

    def reset(self, mask: torch.Tensor) -> None:
        # the reward manager resets after the simulation took the reset state
        masked_assign(self._prev, mask, self._env.state.joint_vel)


class JointVelL2:
    """||qdot||^2 over ``joints`` (names; empty: every joint), e.g. the arm's alone: a cost on
    fast swings (Isaac Lab's joint_vel_l2 with a joint selection)."""

    def __init__(self, env, joints: Annotated[tuple[str, ...], JOINTS] = ()):
        ids = joint_indices(env.robot, joints, "joints")
        # None keeps the whole row: no gather when every joint counts
        self._ids = None if len(ids) == env.robot.num_joints else torch.tensor(ids, device=env.device)

    def __call__(self, env) -> torch.Tensor:
        vel = env.state.joint_vel if self._ids is None else env.state.joint_vel[:, self._ids]
        return vel.square().sum(-1)


_SOFT_RATIO = Bound(low=0, low_open=True, high=1)


class JointPosLimits:
    """How far the ``joints`` (names; empty: every joint) are outside the middle ``soft_ratio``
    of their ranges, in rad, summed (Isaac Lab's joint_pos_limits on soft limits): with a
    negative weight, a cost that grows as a joint nears its stop, before it sits on it."""

    def __init__(self, env, joints: Annotated[tuple[str, ...], JOINTS] = (),
                 soft_ratio: Annotated[float, _SOFT_RATIO] = 0.9):
        ids = torch.tensor(joint_indices(env.robot, joints, "joints"), device=env.device)
        lower, upper = env.state.joint_lower[ids], env.state.joint_upper[ids]
        mid, half = (upper + lower) / 2, (upper - lower) / 2 * soft_ratio
        self._ids, self._lower, self._upper = ids, mid - half, mid + half

    def __call__(self, env) -> torch.Tensor:
        q = env.state.joint_pos[:, self._ids]
        return ((q - self._upper).clamp(min=0.0) + (self._lower - q).clamp(min=0.0)).sum(-1)


class JointTorqueLimits:
    """How far the ``joints``' drive torques (names; empty: every joint) are past ``soft_ratio``
    of what each drive can give at the joint's speed (the DC-motor torque-speed line where the
    robot has one, else the effort limit), in shares of the effort limit, summed: with a negative
    weight, a cost on running the drives at their limit, which leaves nothing in reserve (a
    heavily loaded robot's leg drives saturate as it sinks onto a knee)."""

    def __init__(self, env, joints: Annotated[tuple[str, ...], JOINTS] = (),
                 soft_ratio: Annotated[float, _SOFT_RATIO] = 0.9):
        robot = env.robot
        ids = joint_indices(robot, joints, "joints")
        sat = [robot.saturation_effort[i] if robot.saturation_effort else 0.0 for i in ids]
        as_tensor = lambda x: torch.tensor(x, dtype=torch.float32, device=env.device)  # noqa: E731
        self._ids = torch.tensor(ids, device=env.device)
        self._effort = as_tensor([robot.effort_limit[i] for i in ids])
        self._velocity = as_tensor([robot.velocity_limit[i] for i in ids])
        self._sat, self._dc = as_tensor(sat), as_tensor(sat) > 0
        self._ratio = soft_ratio

    def __call__(self, env) -> torch.Tensor:
        tau = env.state.joint_torque[:, self._ids]
        speed = env.state.joint_vel[:, self._ids] / self._velocity
        high = torch.where(self._dc, torch.minimum((self._sat * (1.0 - speed)).clamp(min=0.0), self._effort), self._effort)
        low = torch.where(self._dc, torch.maximum((self._sat * (-1.0 - speed)).clamp(max=0.0), -self._effort),
                          -self._effort)
        past = (tau - self._ratio * high).clamp(min=0.0) + (self._ratio * low - tau).clamp(min=0.0)
        return (past / self._effort).sum(-1)


def action_rate_l2(env) -> torch.Tensor:
    am = env.action_manager
    return (am.action - am.prev_action).square().sum(-1)


def target_beyond_limits_l1(env) -> torch.Tensor:
    """||q* - q_lim||_1: how far the PD targets lie outside the joint ranges."""
    q = env.action_manager.targets
    s = env.state
    return ((q - s.joint_upper).clamp(min=0.0) + (s.joint_lower - q).clamp(min=0.0)).sum(-1)


def terminated(env) -> torch.Tensor:
    """1 in the step a world's episode ends in a failure (a termination term other than a
    time-out), else 0: with a negative weight, a penalty on falling (Isaac Lab's
    ``is_terminated``). The env computes terminations before rewards, so this is the step's."""
    return env.termination_manager.terminated.float()


def arm_body_contact(env) -> torch.Tensor:
    """1 while an arm geom touches the trunk, a leg or another arm link (in the step's last
    substep; the ground counts for neither), else 0: with a negative weight, a cost on the arm
    jammed on the body or pushing through it (``Simulation.arm_body_contact``, read from the
    contact arrays on the device; on the mujoco backend from the step after its first call)."""
    return env.sim.arm_body_contact().float()
