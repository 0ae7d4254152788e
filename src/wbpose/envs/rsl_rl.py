"""rsl_rl's VecEnv over a ManagerBasedRLEnv: TensorDict observation groups and time-outs."""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from wbpose.config import to_dict


class RslRlVecEnv(VecEnv):
    def __init__(self, env):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device
        self.cfg = to_dict(env.cfg)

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
        obs, rewards, dones, extras = self.env.step(actions)
        extras = dict(extras)
        extras["time_outs"] = extras["time_outs"].float()
        return self._td(obs), rewards, dones.long(), extras
