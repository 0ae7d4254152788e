"""The MDP terms any task may use: observations, rewards, terminations and events that read
only the robot state, the action manager and the robot's config, and the terrain curriculum's
level bookkeeping (``TerrainLevelsBase``), which a task's curriculum completes with its rule.

A task's own ``mdp`` package re-exports these next to its task-specific terms, so a task config
writes ``mdp.joint_torque_l2`` and ``mdp.keypoint_tracking`` alike. Nothing here imports a task:
what a term needs of one (a command's name, a joint count) is one of its parameters.
"""

from wbpose.envs.mdp.curriculum import *  # noqa: F403
from wbpose.envs.mdp.curriculum import __all__ as _curriculum
from wbpose.envs.mdp.events import *  # noqa: F403
from wbpose.envs.mdp.events import __all__ as _events
from wbpose.envs.mdp.observations import *  # noqa: F403
from wbpose.envs.mdp.observations import __all__ as _observations
from wbpose.envs.mdp.rewards import *  # noqa: F403
from wbpose.envs.mdp.rewards import __all__ as _rewards
from wbpose.envs.mdp.terminations import *  # noqa: F403
from wbpose.envs.mdp.terminations import __all__ as _terminations

__all__ = [*_observations, *_rewards, *_terminations, *_events, *_curriculum]
