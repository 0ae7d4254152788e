"""Environments: the manager-based RL env, its config, and the rsl_rl wrapper."""

from wbpose.envs.env import ManagerBasedRLEnv
from wbpose.envs.env_cfg import EnvCfg, SceneCfg, SimSettingsCfg

__all__ = ["EnvCfg", "ManagerBasedRLEnv", "SceneCfg", "SimSettingsCfg"]
