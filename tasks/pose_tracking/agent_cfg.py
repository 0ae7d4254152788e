"""The paper's agent: PPO (rsl_rl) with legged_gym's hyper-parameters, MLPs [512, 256, 128],
except the initial action std (0.5, legged_gym 1.0) and the entropy coefficient (0.005, legged_gym
0.01): with action scale 0.5, std 1.0 moves the PD targets by 0.5 rad, most early episodes end
on a knee, and the progress reward pays noise that sets new closest distances, so the std grew
instead of shrinking (a CPU A/B of the two).

The run is 12600 iterations: 3000 with the std learned under the entropy bonus, then the
exploration schedule (``agent.schedule``): no bonus, and every 1200 iterations each action's std
set back to 0.15, the last restart 1200 iterations before the end. The restarts are what moved
the shipped policy's mean once its std had fallen to a few hundredths (docs/training.md)."""

from __future__ import annotations

import dataclasses

from wbpose.agents import AgentCfg, ModelCfg, PPOCfg, ScheduleCfg


@dataclasses.dataclass
class PoseTrackingAgentCfg(AgentCfg):
    experiment_name: str = "pose_tracking"
    max_iterations: int = 12600
    algorithm: PPOCfg = dataclasses.field(default_factory=lambda: PPOCfg(entropy_coef=0.005))
    actor: ModelCfg = dataclasses.field(default_factory=lambda: ModelCfg(init_std=0.5))
    schedule: ScheduleCfg = dataclasses.field(
        default_factory=lambda: ScheduleCfg(start=3000, every=1200, action_std=0.15, entropy_coef=0.0))


@dataclasses.dataclass
class PoseTrackingFlatAgentCfg(PoseTrackingAgentCfg):
    experiment_name: str = "pose_tracking_flat"
