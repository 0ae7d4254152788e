"""The configuration of a manager-based RL environment: scene, simulation, and the terms."""

from __future__ import annotations

import dataclasses

from wbpose.managers.terms import (
    CommandTermCfg,
    CurriculumTermCfg,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    RewardTermCfg,
    TerminationTermCfg,
)
from wbpose.terrains.generator import TerrainCfg


@dataclasses.dataclass
class SceneCfg:
    robot: str = "alma"
    num_envs: int = 4096
    terrain: TerrainCfg | None = None
    """A grid of terrain cells, or None for a flat plane."""


@dataclasses.dataclass
class SimSettingsCfg:
    """What an env sets of ``wbpose.sim.SimCfg``: fields of the same name pass through to it."""

    timestep: float = 0.005
    decimation: int = 4
    """Policy at 1 / (timestep * decimation) Hz: 50 Hz by default."""
    nconmax: int = 32
    njmax: int = 160
    iterations: int = 10
    ls_iterations: int = 20
    cone: str | None = None
    """The friction cone, "pyramidal" or "elliptic"; None: the robot MJCF's (ALMA: pyramidal)."""
    impratio: float | None = None
    """Frictional-to-normal contact impedance ratio; None: the robot MJCF's (ALMA: 100)."""
    max_speed: float = 1000.0
    """A world with any |qvel| entry (m/s, rad/s) above this is reset and counted as diverged."""
    max_base_speed: float = 20.0
    """The same for the base's speed (m/s): a world the contact solver threw (SimCfg)."""
    backend: str = "warp"
    """Physics: "warp" (mujoco_warp) or "mujoco" (C MuJoCo on the host threads; device=cpu
    only, several times faster there: wbpose.sim.host)."""
    threads: int = 0
    """Threads of the mujoco backend; 0: one per CPU core."""
    cuda_graph: bool = True
    """Capture the physics step in a CUDA graph (CUDA devices only)."""
    graph_env_step: bool = True
    """On CUDA, capture the whole env step (physics + every manager) in one CUDA graph after
    a few eager steps; the Python work per step is then one replay."""


@dataclasses.dataclass
class EnvCfg:
    scene: SceneCfg = dataclasses.field(default_factory=SceneCfg)
    sim: SimSettingsCfg = dataclasses.field(default_factory=SimSettingsCfg)
    episode_length_s: float = 12.0
    seed: int = 42
    device: str = ""
    """cuda, cuda:<i> or cpu; empty: CUDA when available."""
    log_interval: int = 24
    """Policy steps between two log samples (episode sums, terminations, command metrics):
    one per rsl_rl iteration of 24 steps. On CUDA they are computed outside the step's graph."""
    actions: dict[str, JointPositionActionCfg] = dataclasses.field(default_factory=dict)
    observations: dict[str, ObservationGroupCfg] = dataclasses.field(default_factory=dict)
    commands: dict[str, CommandTermCfg] = dataclasses.field(default_factory=dict)
    rewards: dict[str, RewardTermCfg] = dataclasses.field(default_factory=dict)
    terminations: dict[str, TerminationTermCfg] = dataclasses.field(default_factory=dict)
    events: dict[str, EventTermCfg] = dataclasses.field(default_factory=dict)
    curriculum: dict[str, CurriculumTermCfg] = dataclasses.field(default_factory=dict)
