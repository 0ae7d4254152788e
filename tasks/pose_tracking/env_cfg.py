"""pose_tracking: the whole-body EE pose tracking task of Portela et al. (ICRA 2025).

Every number below is from the paper unless its comment says otherwise: 54-value observation,
18 actions q* = 0.5 a + q_def, a new keypoint command every 4 s with the tracking reward in
its last 2 s, 12 s episodes, termination on base and knee contact; domain randomisation (EE
payload U[0, 2] kg, EE impulses U[-10, 10] N every 3-4 s, base pushes U[-0.5, 0.5] m/s,
observation noise); the rough mix (rough, obstacles, stairs up/down, slopes) with the
game-based terrain curriculum and reset states settled on every terrain cell.
``PoseTrackingFlatEnvCfg`` (flat_env_cfg.py) is the same task on a plane.

The file reads top to bottom, one section per manager: actions, commands, observations,
rewards, terminations, events, curriculum, and then the env config that puts them together.
Each section is one factory returning that manager's terms as a dict keyed by term name. Dicts,
not one dataclass per manager with a field per term: the config machinery (wbpose.config) adds
a term to a dict field with ``+env.rewards.<name>.func=module:name`` and switches one off with
``env.rewards.<name>=null``, and a run's ``params/env.yaml`` replays such additions; a
dataclass has a fixed set of fields. The keys stay the same either way
(``env.rewards.<name>.weight=``, ``env.commands.ee_pose.params.<key>=``). A dict keeps its
order, which is the order of the observation layout and of the logs: new terms go at the end.
"""

from __future__ import annotations

import dataclasses
import math

from wbpose.envs import EnvCfg, SceneCfg
from wbpose.managers import (
    CommandTermCfg,
    CurriculumTermCfg,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    ObservationTermCfg,
    RewardTermCfg,
    TerminationTermCfg,
)
from wbpose.tasks.pose_tracking import mdp
from wbpose.terrains import TerrainCfg

COMMAND = "ee_pose"
"""The keypoint command's name: the terms that read it take it as their ``command`` parameter."""

_CMD = {"command": COMMAND}


##
# Actions
##


def action_terms() -> dict[str, JointPositionActionCfg]:
    """PD targets q* = 0.5 a + q_def on every joint."""
    return {"joint_pos": JointPositionActionCfg(scale=0.5, use_default_offset=True)}


##
# Commands
##


def command_terms() -> dict[str, CommandTermCfg]:
    return {COMMAND: CommandTermCfg(mdp.KeypointPoseCommand, params={
        "resampling_time_s": 4.0,
        "reward_window_s": 2.0,
        "cube_size": 0.3,
        "body_offset_xy": 0.2,
        "body_offset_z": (-0.3, 0.1),
        "body_offset_rpy": math.pi / 6,
        "min_height": 0.08,
        # the integral term on the observed targets (mdp/commands.py): off in training; a shipped
        # controller's gain is in its policy.json
        "integral_gain": 0.0,
        "integral_start_s": 1.0,
        "integral_limit": 0.05,
        "integral_max_error": 0.05,
        # hard-command replay in training (mdp/commands.py): off by default
        "replay_probability": 0.0,
        "replay_min_error": 0.05,
        "replay_buffer_size": 4096,
        # the observed command: keypoints (the paper's), or quaternion | euler | rot6d with the
        # paper's separate position and orientation rewards (its representation study; mdp/commands.py)
        "representation": "keypoints",
        # distant targets in training (mdp/commands.py): off by default
        "far_probability": 0.0,
        "far_candidates": 4,
    })}


##
# Observations
##


def policy_terms(noise: bool) -> dict[str, ObservationTermCfg]:
    """The 54-value actor observation. Noise half-widths are legged_gym's / Isaac Lab's."""
    n = (lambda x: x) if noise else (lambda x: 0.0)
    return {
        "projected_gravity": ObservationTermCfg(mdp.projected_gravity, noise=n(0.05), frame="base",
                                                units="1 (unit vector)"),
        "base_lin_vel": ObservationTermCfg(mdp.base_lin_vel, noise=n(0.1), frame="base", units="m/s"),
        "base_ang_vel": ObservationTermCfg(mdp.base_ang_vel, noise=n(0.2), frame="base", units="rad/s"),
        "joint_pos": ObservationTermCfg(mdp.joint_pos_rel, noise=n(0.01), frame="joint, relative to q_def",
                                        units="rad"),
        "last_action": ObservationTermCfg(mdp.last_action, frame="action", units="1 (raw policy output)"),
        "keypoint_error": ObservationTermCfg(mdp.keypoint_error, params=dict(_CMD), frame="base",
                                             units="m (3 keypoints x xyz, target minus current)"),
    }


def observation_groups() -> dict[str, ObservationGroupCfg]:
    """The actor's group with noise; the critic's: the same terms without noise, then what the
    actor cannot see."""
    critic = {
        **policy_terms(noise=False),
        "foot_forces": ObservationTermCfg(mdp.foot_contact_forces, scale=0.01, frame="world", units="10^2 N"),
        "ee_added_mass": ObservationTermCfg(mdp.ee_added_mass, frame="-", units="kg"),
        # the hidden state of the rewards (their phase, the progress term's closest distances)
        "command_phase": ObservationTermCfg(mdp.command_phase, params=dict(_CMD), frame="-", units="1"),
        "keypoint_best_dist": ObservationTermCfg(mdp.keypoint_best_dist, params=dict(_CMD), frame="-", units="m"),
    }
    return {
        "policy": ObservationGroupCfg(policy_terms(noise=True), enable_noise=True),
        "critic": ObservationGroupCfg(critic, enable_noise=False),
    }


##
# Rewards
##


def reward_terms() -> dict[str, RewardTermCfg]:
    return {
        "keypoint_tracking": RewardTermCfg(mdp.keypoint_tracking, weight=13.0, params={**_CMD, "std": 0.05}),
        # x dt like every term (how the paper's weights read): without dt, 80 per metre closed
        # outweighed what standing earns over gamma's ~2 s horizon, and robots lunged at the
        # target and fell on a knee
        "keypoint_progress": RewardTermCfg(mdp.keypoint_progress, weight=80.0, params=dict(_CMD)),
        # max_force None: the paper's term, uncapped (a cap bounds what a single-step spike of
        # the contact solver costs: the term's docstring)
        "feet_contact": RewardTermCfg(mdp.feet_contact_force, weight=0.015,
                                      params={"threshold": 1.0, "max_force": None}),
        "initial_leg_joints": RewardTermCfg(mdp.initial_leg_joints, weight=0.4, params={"std": 0.05}),
        "joint_torque": RewardTermCfg(mdp.joint_torque_l2, weight=-3e-5),
        # the paper's weight: with the arm's armature in the MJCF the wrist's qacc is 10-18 rad/s^2
        # RMS, like the policy step's velocity change; without it, saturated-drive chatter put it
        # at 195-480 and this term outweighed the rest
        "joint_acc": RewardTermCfg(mdp.joint_acc_l2, weight=-3e-6),
        "action_rate": RewardTermCfg(mdp.action_rate_l2, weight=-5e-2),
        "target_limits": RewardTermCfg(mdp.target_beyond_limits_l1, weight=-1.3),
        # not in the paper, off (weight 0: never evaluated): a penalty on base and knee contact,
        # x dt like the rest, e.g. env.rewards.termination.weight=-500 costs 10 at the fall
        "termination": RewardTermCfg(mdp.terminated, weight=0.0),
        # not in the paper, off: a cost per second the arm touches the trunk, a leg or itself (the
        # arm jammed on the body carries a fifth of the far commands' error, docs/training.md)
        "arm_body_contact": RewardTermCfg(mdp.arm_body_contact, weight=0.0),
    }


##
# Terminations
##


def termination_terms() -> dict[str, TerminationTermCfg]:
    return {
        "time_out": TerminationTermCfg(mdp.time_out, time_out=True),
        "base_contact": TerminationTermCfg(mdp.base_contact, params={"threshold": 1.0}),
        "knee_contact": TerminationTermCfg(mdp.knee_contact, params={"threshold": 1.0}),
    }


##
# Events
##


def event_terms() -> dict[str, EventTermCfg]:
    return {
        # reset states settled on every terrain cell (wbpose.envs.initial_states), or those a
        # locomotion policy walked there where the cache holds them (walked=False: settled only)
        "reset_robot": EventTermCfg(mdp.ResetFromDataset, mode="reset", params={
            "source": "settle", "path": "", "per_cell": 16, "duration_s": 2.0, "max_tilt_deg": 55.0,
            "walked": True}),
        # a quarter of the training episodes start the arm in a stored workspace configuration, the
        # rest at q_def: from scratch, 1.26 cm lower flat mean error at 1700 iterations than with
        # every arm at q_def (docs/training.md)
        "arm_start": EventTermCfg(mdp.RandomArmStart, mode="reset", params={
            "probability": 0.25, "min_ee_height": 0.0}),
        "ee_mass": EventTermCfg(mdp.RandomizeEEMass, mode="startup", params={"mass_range": (0.0, 2.0)}),
        "ee_impulse": EventTermCfg(mdp.EEImpulse, mode="interval", interval_range_s=(3.0, 4.0),
                                   params={"force": 10.0}),
        # the paper gives no push interval; 6-10 s puts about one push in most 12 s episodes
        "push_base": EventTermCfg(mdp.push_base, mode="interval", interval_range_s=(6.0, 10.0),
                                  params={"velocity": 0.5}),
    }


##
# Curriculum
##


def curriculum_terms() -> dict[str, CurriculumTermCfg]:
    return {
        # the tracking kernel starts wide and narrows to the paper's 0.05 m as the errors fall
        # (mdp/curriculum.py; start=0.05 is the paper's fixed kernel)
        "tracking_std": CurriculumTermCfg(mdp.TrackingStd, params={
            "reward": "keypoint_tracking", "command": COMMAND, "start": 0.25, "final": 0.05,
            "ratio": 0.5, "rate": 0.05}),
        # the paper's game-based terrain curriculum on the command's errors
        "terrain_levels": CurriculumTermCfg(mdp.TerrainLevels, params={
            "command": COMMAND, "up_position_m": 0.20, "up_orientation_deg": 20.0,
            "down_position_m": 0.80, "down_orientation_deg": 120.0, "max_init_level": 4}),
    }


##
# Environment
##


@dataclasses.dataclass
class PoseTrackingEnvCfg(EnvCfg):
    """The task on the rough mix (``task=pose_tracking``)."""

    scene: SceneCfg = dataclasses.field(default_factory=lambda: SceneCfg(terrain=TerrainCfg()))
    episode_length_s: float = 12.0
    actions: dict[str, JointPositionActionCfg] = dataclasses.field(default_factory=action_terms)
    observations: dict[str, ObservationGroupCfg] = dataclasses.field(default_factory=observation_groups)
    commands: dict[str, CommandTermCfg] = dataclasses.field(default_factory=command_terms)
    rewards: dict[str, RewardTermCfg] = dataclasses.field(default_factory=reward_terms)
    terminations: dict[str, TerminationTermCfg] = dataclasses.field(default_factory=termination_terms)
    events: dict[str, EventTermCfg] = dataclasses.field(default_factory=event_terms)
    curriculum: dict[str, CurriculumTermCfg] = dataclasses.field(default_factory=curriculum_terms)
