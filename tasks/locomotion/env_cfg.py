"""locomotion: base velocity tracking for ALMA on the rough mix, the arm held at q_def.

The legs walk; the arm is not commanded: its joints are not actions, so the action manager holds
their PD targets at q_def (``wbpose.managers.action``: joints no term covers hold q_def), and the
policy observes them like the leg joints. The figures are those of Isaac Lab's ANYmal-D velocity
task (``isaaclab_tasks/manager_based/locomotion/velocity``: velocity_env_cfg.py, config/anymal_d)
unless a comment says otherwise: commands v_x, v_y in [-1, 1] m/s and a yaw rate in [-1, 1]
rad/s (or a heading in [-pi, pi] followed with stiffness 0.5), resampled every 10 s, 2 % of them
standing; 20 s episodes; action q* = 0.5 a + q_def on the 12 leg joints; pushes of U[-0.5, 0.5]
m/s every 10-15 s; the rewards' weights and kernels; legged_gym's terrain curriculum (up after
walking half a cell, down after less than half the commanded distance). The EE payload is the
pose task's, U[0, 2] kg, so that a locomotion policy carries what the pose task's arm will hold.
``LocomotionFlatEnvCfg`` (flat_env_cfg.py) is the same task on a plane.

No height scan: the library has no height-scan observation, so the policy walks the rough mix
blind (proprioception only, as the pose task does).

The file reads as the pose task's env_cfg.py does: one factory per manager, then the env config.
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
from wbpose.robots.alma.config import LEG_JOINTS
from wbpose.tasks.locomotion import mdp
from wbpose.terrains import TerrainCfg

COMMAND = "base_velocity"
"""The velocity command's name: the terms that read it take it as their ``command`` parameter."""

_CMD = {"command": COMMAND}


##
# Actions
##


def action_terms() -> dict[str, JointPositionActionCfg]:
    """PD targets q* = 0.5 a + q_def on the leg joints only (the pose task's scale); the arm's
    targets stay at q_def."""
    return {"joint_pos": JointPositionActionCfg(joint_names=LEG_JOINTS, scale=0.5, use_default_offset=True)}


##
# Commands
##


def command_terms() -> dict[str, CommandTermCfg]:
    return {COMMAND: CommandTermCfg(mdp.BaseVelocityCommand, params={
        "resampling_time_s": 10.0,
        "lin_vel_x": (-1.0, 1.0),
        "lin_vel_y": (-1.0, 1.0),
        "ang_vel_z": (-1.0, 1.0),
        "standing_share": 0.02,
        "heading_command": True,
        "heading_share": 1.0,
        "heading_range": (-math.pi, math.pi),
        "heading_stiffness": 0.5,
        # not Isaac Lab's: the error metrics (log, play) leave out each command's first second
        "settle_s": 1.0,
    })}


##
# Observations
##


def policy_terms(noise: bool) -> dict[str, ObservationTermCfg]:
    """Isaac Lab's policy observation without the height scan, with all 18 joints (the arm's as
    well: its sag and swing are part of the body's state). Noise half-widths are Isaac Lab's."""
    n = (lambda x: x) if noise else (lambda x: 0.0)
    return {
        "base_lin_vel": ObservationTermCfg(mdp.base_lin_vel, noise=n(0.1), frame="base", units="m/s"),
        "base_ang_vel": ObservationTermCfg(mdp.base_ang_vel, noise=n(0.2), frame="base", units="rad/s"),
        "projected_gravity": ObservationTermCfg(mdp.projected_gravity, noise=n(0.05), frame="base",
                                                units="1 (unit vector)"),
        "velocity_command": ObservationTermCfg(mdp.velocity_command, params=dict(_CMD), frame="base (yaw rate: z)",
                                               units="m/s, m/s, rad/s"),
        "joint_pos": ObservationTermCfg(mdp.joint_pos_rel, noise=n(0.01), frame="joint, relative to q_def",
                                        units="rad"),
        "joint_vel": ObservationTermCfg(mdp.joint_vel, noise=n(1.5), frame="joint", units="rad/s"),
        "last_action": ObservationTermCfg(mdp.last_action, frame="action", units="1 (raw policy output)"),
    }


def observation_groups() -> dict[str, ObservationGroupCfg]:
    """The actor's group with noise; the critic's: the same terms without noise, then the feet's
    contact forces and the payload."""
    critic = {
        **policy_terms(noise=False),
        "foot_forces": ObservationTermCfg(mdp.foot_contact_forces, scale=0.01, frame="world", units="10^2 N"),
        "ee_added_mass": ObservationTermCfg(mdp.ee_added_mass, frame="-", units="kg"),
    }
    return {
        "policy": ObservationGroupCfg(policy_terms(noise=True), enable_noise=True),
        "critic": ObservationGroupCfg(critic, enable_noise=False),
    }


##
# Rewards
##


def reward_terms() -> dict[str, RewardTermCfg]:
    std = math.sqrt(0.25)  # Isaac Lab's kernel, legged_gym's tracking_sigma 0.25
    return {
        "track_lin_vel_xy": RewardTermCfg(mdp.track_lin_vel_xy_exp, weight=1.0, params={**_CMD, "std": std}),
        "track_ang_vel_z": RewardTermCfg(mdp.track_ang_vel_z_exp, weight=0.5, params={**_CMD, "std": std}),
        "lin_vel_z": RewardTermCfg(mdp.lin_vel_z_l2, weight=-2.0),
        "ang_vel_xy": RewardTermCfg(mdp.ang_vel_xy_l2, weight=-0.05),
        "joint_torque": RewardTermCfg(mdp.joint_torque_l2, weight=-1.0e-5),
        "joint_acc": RewardTermCfg(mdp.joint_acc_l2, weight=-2.5e-7),
        "action_rate": RewardTermCfg(mdp.action_rate_l2, weight=-0.01),
        "feet_air_time": RewardTermCfg(mdp.FeetAirTime, weight=0.125, params={**_CMD, "threshold": 0.5}),
        # the thighs are the RobotCfg's knee geoms, whose contact also ends the episode (as in the
        # pose task): this term then prices the fall's last step, the base's likewise
        "undesired_contacts": RewardTermCfg(mdp.undesired_contacts, weight=-1.0, params={"threshold": 1.0}),
        # Isaac Lab's rough task: weight 0 (never evaluated); the flat variant sets -5
        "flat_orientation": RewardTermCfg(mdp.flat_orientation_l2, weight=0.0),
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
        # the pose task's reset: states settled at q_def on every terrain cell (shared cache); not
        # the walked states a locomotion policy collects for the pose task (walked=False)
        "reset_robot": EventTermCfg(mdp.ResetFromDataset, mode="reset", params={
            "source": "settle", "path": "", "per_cell": 16, "duration_s": 2.0, "max_tilt_deg": 55.0,
            "walked": False}),
        "ee_mass": EventTermCfg(mdp.RandomizeEEMass, mode="startup", params={"mass_range": (0.0, 2.0)}),
        "push_base": EventTermCfg(mdp.push_base, mode="interval", interval_range_s=(10.0, 15.0),
                                  params={"velocity": 0.5}),
    }


##
# Curriculum
##


def curriculum_terms() -> dict[str, CurriculumTermCfg]:
    return {
        "terrain_levels": CurriculumTermCfg(mdp.TerrainLevelsVel, params={
            **_CMD, "up_share": 0.5, "down_share": 0.5, "max_init_level": 5}),
    }


##
# Environment
##


@dataclasses.dataclass
class LocomotionEnvCfg(EnvCfg):
    """The task on the rough mix (``task=locomotion``)."""

    scene: SceneCfg = dataclasses.field(default_factory=lambda: SceneCfg(terrain=TerrainCfg()))
    episode_length_s: float = 20.0
    actions: dict[str, JointPositionActionCfg] = dataclasses.field(default_factory=action_terms)
    observations: dict[str, ObservationGroupCfg] = dataclasses.field(default_factory=observation_groups)
    commands: dict[str, CommandTermCfg] = dataclasses.field(default_factory=command_terms)
    rewards: dict[str, RewardTermCfg] = dataclasses.field(default_factory=reward_terms)
    terminations: dict[str, TerminationTermCfg] = dataclasses.field(default_factory=termination_terms)
    events: dict[str, EventTermCfg] = dataclasses.field(default_factory=event_terms)
    curriculum: dict[str, CurriculumTermCfg] = dataclasses.field(default_factory=curriculum_terms)
