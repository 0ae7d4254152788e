"""The locomotion agent: PPO (rsl_rl) with Isaac Lab's ANYmal-D rough hyper-parameters, which are
legged_gym's (the AgentCfg defaults: 24 steps per env, 5 epochs, 4 mini-batches, lr 1e-3 adaptive
on KL 0.01, gamma 0.99, lambda 0.95, clip 0.2), MLPs [512, 256, 128] ELU, entropy coefficient
0.005 and 1500 iterations, but an initial action std of 0.5 (Isaac Lab: 1.0). The task ends an
episode when a thigh touches the ground, which Isaac Lab's does not: at std 1.0 the random leg
targets put a thigh down within a quarter second, and the episodes stay that short
(docs/locomotion.md). The flat variant keeps the networks (Isaac Lab's ANYmal-D flat uses
[128, 128, 128] and 300 iterations; one network size for both keeps their checkpoints
interchangeable)."""

from __future__ import annotations

import dataclasses

from wbpose.agents import AgentCfg, ModelCfg, PPOCfg


@dataclasses.dataclass
class LocomotionAgentCfg(AgentCfg):
    experiment_name: str = "locomotion"
    max_iterations: int = 1500
    algorithm: PPOCfg = dataclasses.field(default_factory=lambda: PPOCfg(entropy_coef=0.005))
    actor: ModelCfg = dataclasses.field(default_factory=lambda: ModelCfg(init_std=0.5))


@dataclasses.dataclass
class LocomotionFlatAgentCfg(LocomotionAgentCfg):
    experiment_name: str = "locomotion_flat"
