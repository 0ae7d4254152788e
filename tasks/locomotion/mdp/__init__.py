"""The locomotion MDP: the base velocity command and the terms tied to it, next to the generic
terms of ``wbpose.envs.mdp`` (re-exported, so the task config reads every term as ``mdp.<name>``)."""

from wbpose.envs.mdp import *  # noqa: F403
from wbpose.tasks.locomotion.mdp.commands import BaseVelocityCommand, VelocityEvaluation
from wbpose.tasks.locomotion.mdp.curriculum import TerrainLevelsVel
from wbpose.tasks.locomotion.mdp.observations import velocity_command
from wbpose.tasks.locomotion.mdp.rewards import (
    FeetAirTime,
    ang_vel_xy_l2,
    flat_orientation_l2,
    lin_vel_z_l2,
    track_ang_vel_z_exp,
    track_lin_vel_xy_exp,
    undesired_contacts,
)
