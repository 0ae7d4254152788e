"""The configuration of a manager-based RL environment: scene, simulation, and the terms."""

from __future__ import annotations

import dataclasses

from wbpose.config import at_least, positive
from wbpose.managers.terms import (
    CommandTermCfg,
    CurriculumTermCfg,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    RewardTermCfg,
    TerminationTermCfg,
)
from wbpose.sim.simulation import SimCfg
from wbpose.terrains.generator import TerrainCfg


@dataclasses.dataclass
class SceneCfg:
    robot: str = "alma"
    num_envs: int = at_least(1, 4096)
    terrain: TerrainCfg | None = None
    """A grid of terrain cells, or None for a flat plane."""


@dataclasses.dataclass
class EnvCfg:
    scene: SceneCfg = dataclasses.field(default_factory=SceneCfg)
    sim: SimCfg = dataclasses.field(default_factory=SimCfg)
    """The physics settings (``env.sim.<field>=``); the worlds are ``scene.num_envs``, on ``device``."""
    episode_length_s: float = positive(12.0)
    seed: int = 42
    device: str = ""
    """cuda, cuda:<i> or cpu; empty: CUDA when available."""
    log_interval: int = at_least(1, 24)
    """Policy steps between two log samples (episode sums, terminations, command metrics):
    one per rsl_rl iteration of 24 steps. On CUDA they are computed outside the step's graph."""
    actions: dict[str, JointPositionActionCfg] = dataclasses.field(default_factory=dict)
    observations: dict[str, ObservationGroupCfg] = dataclasses.field(default_factory=dict)
    commands: dict[str, CommandTermCfg] = dataclasses.field(default_factory=dict)
    rewards: dict[str, RewardTermCfg] = dataclasses.field(default_factory=dict)
    terminations: dict[str, TerminationTermCfg] = dataclasses.field(default_factory=dict)
    events: dict[str, EventTermCfg] = dataclasses.field(default_factory=dict)
    curriculum: dict[str, CurriculumTermCfg] = dataclasses.field(default_factory=dict)


def adapt_to_commands(cfg: EnvCfg) -> EnvCfg:
    """Let each command term fit the config's other terms to its own settings (a class method
    ``adapt_config(cfg, name)`` on the term, where it has one: e.g. the pose command's
    representation swaps the observation and reward terms that read it). Run on the resolved
    config before the env is built, so that what is recorded and printed is what runs; a term's
    hook must be idempotent. Returns ``cfg``, changed in place."""
    for name, term in cfg.commands.items():
        hook = getattr(term.func, "adapt_config", None)
        if hook is not None:
            hook(cfg, name)
    return cfg
