"""pose_tracking: the whole-body EE pose tracking task of Portela et al. (ICRA 2025).

Flat ground here; every number below is from the paper (see shared/reference/spec.md):
54-value observation, 18 actions q* = 0.5 a + q_def, a new keypoint command every 4 s with
the tracking reward in its last 2 s, 12 s episodes, termination on base and knee contact.
"""

from __future__ import annotations

import dataclasses

from wbpose.envs import EnvCfg
from wbpose.managers import (
    CommandTermCfg,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    ObservationTermCfg,
    RewardTermCfg,
    TerminationTermCfg,
)
from wbpose.tasks.pose_tracking.mdp import commands, events, observations as obs, rewards, terminations

COMMAND = "ee_pose"


def policy_terms(noise: bool) -> dict[str, ObservationTermCfg]:
    """The 54-value actor observation. Noise half-widths are legged_gym's / Isaac Lab's."""
    n = (lambda x: x) if noise else (lambda x: 0.0)
    return {
        "projected_gravity": ObservationTermCfg(obs.projected_gravity, noise=n(0.05), frame="base", units="1 (unit vector)"),
        "base_lin_vel": ObservationTermCfg(obs.base_lin_vel, noise=n(0.1), frame="base", units="m/s"),
        "base_ang_vel": ObservationTermCfg(obs.base_ang_vel, noise=n(0.2), frame="base", units="rad/s"),
        "joint_pos": ObservationTermCfg(obs.joint_pos_rel, noise=n(0.01), frame="joint, relative to q_def", units="rad"),
        "last_action": ObservationTermCfg(obs.last_action, frame="action", units="1 (raw policy output)"),
        "keypoint_error": ObservationTermCfg(obs.keypoint_error, params={"command": COMMAND}, frame="base",
                                             units="m (3 keypoints x xyz, target minus current)"),
    }


@dataclasses.dataclass
class PoseTrackingEnvCfg(EnvCfg):
    def __post_init__(self):
        self.episode_length_s = 12.0
        self.actions = {"joint_pos": JointPositionActionCfg(scale=0.5, use_default_offset=True)}
        self.commands = {COMMAND: CommandTermCfg(commands.KeypointPoseCommand, params={
            "resampling_time_s": 4.0,
            "reward_window_s": 2.0,
            "cube_size": 0.3,
            "body_offset_xy": 0.2,
            "body_offset_z": (-0.3, 0.1),
            "body_offset_rpy": 0.5235987755982988,
            "min_height": 0.08,
        })}
        self.observations = {
            "policy": ObservationGroupCfg(policy_terms(noise=True), enable_noise=True),
            "critic": ObservationGroupCfg({**policy_terms(noise=False),
                                           "foot_forces": ObservationTermCfg(obs.foot_contact_forces, scale=0.01,
                                                                             frame="world", units="10^2 N")},
                                          enable_noise=False),
        }
        c = {"command": COMMAND}
        self.rewards = {
            "keypoint_tracking": RewardTermCfg(rewards.keypoint_tracking, weight=13.0, params={**c, "std": 0.05}),
            "keypoint_progress": RewardTermCfg(rewards.keypoint_progress, weight=80.0, params=c),
            "feet_contact": RewardTermCfg(rewards.feet_contact_force, weight=0.015, params={"threshold": 1.0}),
            "initial_leg_joints": RewardTermCfg(rewards.initial_leg_joints, weight=0.4, params={"std": 0.05}),
            "joint_torque": RewardTermCfg(rewards.joint_torque_l2, weight=-3e-5),
            "joint_acc": RewardTermCfg(rewards.joint_acc_l2, weight=-3e-6),
            "action_rate": RewardTermCfg(rewards.action_rate_l2, weight=-5e-2),
            "target_limits": RewardTermCfg(rewards.target_beyond_limits_l1, weight=-1.3),
        }
        self.terminations = {
            "time_out": TerminationTermCfg(terminations.time_out, time_out=True),
            "base_contact": TerminationTermCfg(terminations.base_contact, params={"threshold": 1.0}),
            "knee_contact": TerminationTermCfg(terminations.knee_contact, params={"threshold": 1.0}),
        }
        self.events = {
            "reset_robot": EventTermCfg(events.reset_to_default, mode="reset", params={"joint_pos_noise": 0.0}),
        }
        self.curriculum = {}
