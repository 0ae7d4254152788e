"""locomotion: base velocity tracking with the arm held at q_def, rough mix with terrain
curriculum; locomotion_flat: the same on flat ground. ``python -m wbpose.tasks.locomotion.collect_states``
turns a trained locomotion policy into reset states for the pose task (collect_states.py)."""

from wbpose.tasks import TaskSpec, register
from wbpose.tasks.locomotion.agent_cfg import LocomotionAgentCfg, LocomotionFlatAgentCfg
from wbpose.tasks.locomotion.env_cfg import LocomotionEnvCfg
from wbpose.tasks.locomotion.flat_env_cfg import LocomotionFlatEnvCfg

register(TaskSpec("locomotion", LocomotionEnvCfg, LocomotionAgentCfg,
                  "base velocity tracking, arm held at q_def, rough mix with terrain curriculum"))
register(TaskSpec("locomotion_flat", LocomotionFlatEnvCfg, LocomotionFlatAgentCfg,
                  "base velocity tracking, arm held at q_def, flat ground"))
