"""The paper's agent: PPO (rsl_rl) with legged_gym's hyper-parameters, MLPs [512, 256, 128]."""

from __future__ import annotations

import dataclasses

from wbpose.agents import AgentCfg


@dataclasses.dataclass
class PoseTrackingAgentCfg(AgentCfg):
    experiment_name: str = "pose_tracking"
    max_iterations: int = 3000


@dataclasses.dataclass
class PoseTrackingFlatAgentCfg(PoseTrackingAgentCfg):
    experiment_name: str = "pose_tracking_flat"
