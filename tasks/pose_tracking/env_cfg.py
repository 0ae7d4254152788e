"""pose_tracking: the whole-body EE pose tracking task of Portela et al. (ICRA 2025).

Every number below is from the paper (see shared/reference/spec.md) unless its comment says
otherwise (the tracking kernel's curriculum): 54-value observation,
18 actions q* = 0.5 a + q_def, a new keypoint command every 4 s with the tracking reward in
its last 2 s, 12 s episodes, termination on base and knee contact; domain randomisation (EE
payload U[0, 2] kg, EE impulses U[-10, 10] N every 3-4 s, base pushes U[-0.5, 0.5] m/s,
observation noise). ``PoseTrackingFlatEnvCfg`` is all of it on a plane;
``PoseTrackingEnvCfg`` adds the rough mix (rough, obstacles, stairs up/down, slopes) with the
game-based terrain curriculum and reset states settled on every terrain cell.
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
from wbpose.managers import CurriculumTermCfg
from wbpose.tasks.pose_tracking.mdp import commands, curriculum, events, observations as obs, rewards, terminations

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
class PoseTrackingFlatEnvCfg(EnvCfg):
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
            # the integral term on the observed targets (mdp/commands.py): off in training; the
            # shipped controller's gain is in its policy.json (docs/training-log.md, thirty-seventh session)
            "integral_gain": 0.0,
            "integral_start_s": 1.0,
            "integral_limit": 0.05,
            "integral_max_error": 0.05,
            # hard-command replay in training (mdp/commands.py): off by default
            "replay_probability": 0.0,
            "replay_min_error": 0.05,
            "replay_buffer_size": 4096,
        })}
        c = {"command": COMMAND}
        self.observations = {
            "policy": ObservationGroupCfg(policy_terms(noise=True), enable_noise=True),
            "critic": ObservationGroupCfg({**policy_terms(noise=False),
                                           "foot_forces": ObservationTermCfg(obs.foot_contact_forces, scale=0.01,
                                                                             frame="world", units="10^2 N"),
                                           "ee_added_mass": ObservationTermCfg(obs.ee_added_mass, frame="-",
                                                                               units="kg"),
                                           # the hidden state of the rewards (their phase, the
                                           # progress term's closest distances)
                                           "command_phase": ObservationTermCfg(obs.command_phase, params=c,
                                                                               frame="-", units="1"),
                                           "keypoint_best_dist": ObservationTermCfg(
                                               obs.keypoint_best_dist, params=c, frame="-", units="m")},
                                          enable_noise=False),
        }
        self.rewards = {
            "keypoint_tracking": RewardTermCfg(rewards.keypoint_tracking, weight=13.0, params={**c, "std": 0.05}),
            # x dt like every term (the paper's weights as the spec reads them): without dt, 80 per
            # metre closed outweighed what standing earns over gamma's ~2 s horizon, and robots
            # lunged at the target and fell on a knee (docs/training-log.md, CPU runs)
            "keypoint_progress": RewardTermCfg(rewards.keypoint_progress, weight=80.0, params=c),
            # max_force (N per foot) None: the paper's term, no cap (its single-step solver spikes:
            # docs/training-log.md, seventeenth session)
            "feet_contact": RewardTermCfg(rewards.feet_contact_force, weight=0.015,
                                          params={"threshold": 1.0, "max_force": None}),
            "initial_leg_joints": RewardTermCfg(rewards.initial_leg_joints, weight=0.4, params={"std": 0.05}),
            "joint_torque": RewardTermCfg(rewards.joint_torque_l2, weight=-3e-5),
            # the paper's weight again since the arm's armature fix (eleventh session): the wrist's
            # qacc had been 195-480 rad/s^2 RMS of saturated-drive chatter, and -3e-7 stood in
            # then; now 10-18, like the policy step's velocity change (scripts/reward_terms.py)
            "joint_acc": RewardTermCfg(rewards.joint_acc_l2, weight=-3e-6),
            "action_rate": RewardTermCfg(rewards.action_rate_l2, weight=-5e-2),
            "target_limits": RewardTermCfg(rewards.target_beyond_limits_l1, weight=-1.3),
            # not in the paper, off (weight 0: never evaluated): a penalty on base and knee contact,
            # x dt like the rest, e.g. env.rewards.termination.weight=-500 costs 10 at the fall
            "termination": RewardTermCfg(rewards.terminated, weight=0.0),
        }
        self.terminations = {
            "time_out": TerminationTermCfg(terminations.time_out, time_out=True),
            "base_contact": TerminationTermCfg(terminations.base_contact, params={"threshold": 1.0}),
            "knee_contact": TerminationTermCfg(terminations.knee_contact, params={"threshold": 1.0}),
        }
        self.events = {
            "reset_robot": EventTermCfg(events.reset_to_default, mode="reset", params={"joint_pos_noise": 0.0}),
            # off: every episode's arm starts at q_def (docs/training.md says what it is for)
            "arm_start": EventTermCfg(events.RandomArmStart, mode="reset", params={
                "probability": 0.0, "min_ee_height": 0.0}),
            "ee_mass": EventTermCfg(events.RandomizeEEMass, mode="startup", params={"mass_range": (0.0, 2.0)}),
            "ee_impulse": EventTermCfg(events.EEImpulse, mode="interval", interval_range_s=(3.0, 4.0),
                                       params={"force": 10.0}),
            # the paper gives no push interval; 6-10 s puts about one push in most 12 s episodes
            "push_base": EventTermCfg(events.push_base, mode="interval", interval_range_s=(6.0, 10.0),
                                      params={"velocity": 0.5}),
        }
        # the tracking kernel starts wide and narrows to the paper's 0.05 m as the errors fall
        # (mdp/curriculum.py; start=0.05 is the paper's fixed kernel)
        self.curriculum = {"tracking_std": CurriculumTermCfg(curriculum.TrackingStd, params={
            "reward": "keypoint_tracking", "command": COMMAND, "start": 0.25, "final": 0.05,
            "ratio": 0.5, "rate": 0.05})}


@dataclasses.dataclass
class PoseTrackingEnvCfg(PoseTrackingFlatEnvCfg):
    def __post_init__(self):
        from wbpose.terrains import TerrainCfg

        super().__post_init__()
        self.scene.terrain = TerrainCfg()
        self.events["reset_robot"] = EventTermCfg(events.ResetFromDataset, mode="reset", params={
            "source": "settle", "path": "", "per_cell": 16, "duration_s": 2.0, "max_tilt_deg": 55.0})
        self.curriculum["terrain_levels"] = CurriculumTermCfg(curriculum.TerrainLevels, params={
            "command": COMMAND, "up_position_m": 0.20, "up_orientation_deg": 20.0,
            "down_position_m": 0.80, "down_orientation_deg": 120.0, "max_init_level": 4})
