"""pose_tracking: whole-body end-effector pose tracking (flat ground)."""

from wbpose.tasks import TaskSpec, register
from wbpose.tasks.pose_tracking.agent_cfg import PoseTrackingAgentCfg
from wbpose.tasks.pose_tracking.env_cfg import PoseTrackingEnvCfg

register(TaskSpec("pose_tracking", PoseTrackingEnvCfg, PoseTrackingAgentCfg,
                  "whole-body EE pose tracking, keypoint command, flat ground"))
