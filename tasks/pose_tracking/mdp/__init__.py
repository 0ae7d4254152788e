"""The pose-tracking MDP: the keypoint command and the terms tied to it, next to the generic
terms of ``wbpose.envs.mdp`` (re-exported, so the task config reads every term as ``mdp.<name>``).

Task-specific here: ``KeypointPoseCommand`` (commands.py, with its Warp kernels in kernels.py),
the keypoint observations and rewards, the arm start from the pose workspace (events.py) and the
curricula on the command's errors (curriculum.py). The generic terms also stay importable from
this package's modules under their former names (``wbpose.tasks.pose_tracking.mdp.rewards:
joint_torque_l2``), which the ``params/env.yaml`` of existing runs store.
"""

from wbpose.envs.mdp import *  # noqa: F403
from wbpose.tasks.pose_tracking.mdp import commands, curriculum, events, kernels, observations, rewards, terminations
from wbpose.tasks.pose_tracking.mdp.commands import KeypointPoseCommand, cube_keypoints
from wbpose.tasks.pose_tracking.mdp.curriculum import TerrainLevels, TrackingStd
from wbpose.tasks.pose_tracking.mdp.events import RandomArmStart
from wbpose.tasks.pose_tracking.mdp.observations import (command_phase, keypoint_best_dist, keypoint_error,
                                                        pose_best_error, pose_error)
from wbpose.tasks.pose_tracking.mdp.rewards import keypoint_progress, keypoint_tracking, pose_progress, pose_tracking
