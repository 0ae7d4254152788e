"""rsl_rl's VecEnv over a ManagerBasedRLEnv: TensorDict observation groups and time-outs."""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from wbpose.config import to_dict


class EnvCfgRecord(dict):
    """The env config as plain data, with the ``to_dict()`` that rsl_rl's W&B and Neptune writers
    call to upload it: their fallback, ``dataclasses.asdict``, takes no dict, and a dataclass
    itself would hand them the terms' functions."""

    def to_dict(self) -> dict:
        return dict(self)


class RslRlVecEnv(VecEnv):
    def __init__(self, env):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device
        self.cfg = EnvCfgRecord(to_dict(env.cfg))
        # set by train.py's SIGINT/SIGTERM handler: the next step ends training (KeyboardInterrupt).
        # A handler that raised itself could land inside a finaliser (warp's array.__del__), where
        # Python prints the exception and carries on: training then ran on to max_iterations.
        self.stop_signal: int | None = None

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl_rl randomises episode lengths at the start of training (init_at_random_ep_len)
        self.env.episode_length_buf.copy_(value)

    def _td(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(dict(obs), batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._td(self.env.get_observations())

    def step(self, actions: torch.Tensor):
        if self.stop_signal is not None:
            raise KeyboardInterrupt(f"signal {self.stop_signal}")
        obs, rewards, dones, extras = self.env.step(actions)
        extras = dict(extras)
        extras["time_outs"] = extras["time_outs"].float()
        return self._td(obs), rewards, dones.long(), extras
