"""The manager-based RL environment on MuJoCo-Warp.

One step, in order:
    actions -> PD targets -> physics (decimation substeps, one graph on CUDA)
    -> derived robot state, computed once -> commands update (keypoints, errors)
    -> terminations -> rewards -> reset of finished worlds (curriculum, events, managers)
    -> new commands where due -> interval events -> observations.
Resets are masked, never indexed: no host-device synchronisation anywhere in the step.
Worlds whose physics went non-finite (or overflowed) are reset like failures, their reward
zeroed, and counted in the log; training goes on.
"""

from __future__ import annotations

import dataclasses
import gc
import math

import torch

from wbpose.envs.env_cfg import EnvCfg, adapt_to_commands
from wbpose.envs.state import RobotState
from wbpose.managers import (
    ActionManager,
    CommandManager,
    CurriculumManager,
    EventManager,
    ObservationManager,
    RewardManager,
    TerminationManager,
)
from wbpose.errors import closest
from wbpose.managers.base import TermConfigError, masked_assign
from wbpose.sim import Simulation, build_model


class ManagerBasedRLEnv:
    def __init__(self, cfg: EnvCfg):
        from wbpose.robots import get as get_robot

        self.cfg = adapt_to_commands(cfg)
        self.robot = get_robot(cfg.scene.robot)
        torch.manual_seed(cfg.seed)
        self.terrain = None
        if cfg.scene.terrain is not None:
            from wbpose.terrains import TerrainGenerator

            self.terrain = TerrainGenerator(cfg.scene.terrain)
        # a copy: the simulation keeps the settings it was built with
        self.sim = Simulation(build_model(self.robot, self.terrain), self.robot, dataclasses.replace(cfg.sim),
                              num_worlds=cfg.scene.num_envs, device=cfg.device or None)
        self.num_envs = cfg.scene.num_envs
        self.device = self.sim.torch_device
        self.step_dt = self.sim.step_dt
        self.max_episode_length = int(math.ceil(cfg.episode_length_s / self.step_dt))
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.common_step_counter = 0
        self.state = RobotState(self.sim)
        self.state.update()
        n = self.num_envs
        self._setup_terrain()
        self.reset_buf = torch.ones(n, dtype=torch.bool, device=self.device)
        self.unstable_count = torch.zeros((), dtype=torch.long, device=self.device)
        # pose and joints at each world's reset (commands and the leg-joint reward read them)
        self.reset_base_pos_w = self.state.base_pos_w.clone()
        self.reset_base_quat_w = self.state.base_quat_w.clone()
        self.reset_joint_pos = self.state.joint_pos.clone()
        self.event_mask = self.reset_buf
        self.curriculum_mask = self.reset_buf
        self.extras: dict = {"log": {}}
        # set_training(True) sets it; reset terms meant for training only read it (a tensor, not a
        # Python flag: a captured CUDA graph reads it at every replay)
        self.training_flag = torch.zeros((), dtype=torch.bool, device=self.device)
        self._graph = None
        self._graph_wanted = bool(cfg.sim.graph_env_step and self.sim.device.startswith("cuda"))
        self._eager_steps = 0

        self.action_manager = ActionManager(cfg.actions, self)
        self.event_manager = EventManager(cfg.events, self)
        self.command_manager = CommandManager(cfg.commands, self)
        self.reward_manager = RewardManager(cfg.rewards, self)
        self.termination_manager = TerminationManager(cfg.terminations, self)
        self.curriculum_manager = CurriculumManager(cfg.curriculum, self)
        self.observation_manager = ObservationManager(cfg.observations, self)
        self.num_actions = self.action_manager.num_actions

        self.event_manager.apply("startup", torch.ones(n, dtype=torch.bool, device=self.device))
        self.reset(episode_ended=False)

    def _setup_terrain(self) -> None:
        """Cell origins, each world's (level, type) cell, and the coarse height map."""
        n, dev = self.num_envs, self.device
        if self.terrain is None:
            self.terrain_origins = torch.zeros(1, 1, 3, device=dev)
            self.terrain_col_types = ["flat"]
            self.terrain_height = None
        else:
            from wbpose.terrains import HeightMap

            self.terrain_origins = torch.as_tensor(self.terrain.cell_origins, dtype=torch.float32, device=dev)
            self.terrain_col_types = list(self.terrain.col_types)
            self.height_map = HeightMap(self.terrain, device=dev)
            self.terrain_height = self.height_map.query
        cols = self.terrain_origins.shape[1]
        self.terrain_levels = torch.zeros(n, dtype=torch.long, device=dev)
        self.terrain_types = torch.arange(n, device=dev) % cols

    @property
    def env_origins(self) -> torch.Tensor:
        """(N, 3) the centre of each world's terrain cell, at the terrain's height there."""
        return self.terrain_origins[self.terrain_levels, self.terrain_types]

    # ------------------------------------------------------------------ stepping
    _EAGER_STEPS_BEFORE_CAPTURE = 3
    """Steps this env object runs eagerly before it captures the step: the managers' first
    computations (which check the terms' values, and set up what they keep) run there. Counted
    apart from ``common_step_counter``, which a resumed run's checkpoint sets far past it."""

    def step(self, action: torch.Tensor):
        """One policy step; returns (obs, rewards, dones, extras) like rsl_rl expects."""
        log_now = self.common_step_counter % self.cfg.log_interval == 0
        if self._graph is None and self._graph_wanted and self._eager_steps >= self._EAGER_STEPS_BEFORE_CAPTURE:
            self._capture()
        if self._graph is not None:
            self._action_in.copy_(action)
            self._graph.replay()
            # the graph rewrites its outputs at every replay: hand out copies
            obs, rewards, dones, time_outs, terminated, log = self._out
            obs = {k: v.clone() for k, v in obs.items()}
            rewards, dones, time_outs, terminated = rewards.clone(), dones.clone(), time_outs.clone(), terminated.clone()
            log = {k: v.clone() for k, v in log.items()} if log_now else {}
            if log_now:  # read from persistent buffers after the replay: not worth a place in every step's graph
                log.update(self._episode_logs())
        else:
            self._step_impl(action.to(self.device), full_log=log_now)
            self._eager_steps += 1
            obs, rewards, dones, time_outs, terminated, log = self._out
        self.common_step_counter += 1
        self.obs_buf = obs
        self.extras = {"log": log, "time_outs": time_outs, "terminated": terminated}
        return obs, rewards, dones, self.extras

    def _capture(self) -> None:
        """Record one whole step (actions to observations) as a CUDA graph."""
        self._action_in = self.action_manager.action.clone()
        graph = torch.cuda.CUDAGraph()
        # Garbage still in reference cycles (e.g. the settling Simulation of the initial states)
        # must not be freed mid-capture: destroying its Warp graphs there aborts the capture.
        gc.collect()
        gc.disable()
        try:
            with torch.cuda.graph(graph, stream=torch.cuda.current_stream(self.device)), self.sim.outer_capture():
                self._step_impl(self._action_in, full_log=False)
        finally:
            gc.enable()
        self._graph = graph

    def _step_impl(self, action: torch.Tensor, full_log: bool) -> None:
        """The step itself: tensor work only (no host sync, no Python state), so that it can be
        captured once and replayed."""
        self.action_manager.process(action)
        self.sim.step()
        self.episode_length_buf += 1
        self.state.update()
        unstable = self.sim.unstable()
        self.command_manager.update(self.step_dt)

        dones = self.termination_manager.compute()
        time_outs = self.termination_manager.time_outs & ~unstable
        terminated = (self.termination_manager.terminated | unstable) & ~time_outs
        # a diverged step earns nothing, and its terms stay out of the episode logs too
        rewards = torch.nan_to_num(self.reward_manager.compute(self.step_dt, void=unstable))
        self.reset_buf = dones | unstable
        self.unstable_count += unstable.sum()

        log = self._reset(self.reset_buf)
        self.command_manager.resample(self.reset_buf)
        self.event_manager.apply("interval", torch.ones_like(self.reset_buf), self.step_dt)
        obs = self.observation_manager.compute()
        if full_log:
            log.update(self._episode_logs())
        self._out = (obs, rewards, self.reset_buf, time_outs, terminated, log)

    def _episode_logs(self) -> dict[str, torch.Tensor]:
        """Running means over worlds of their last finished episode / command (persistent
        buffers only): sampling them every ``log_interval`` steps loses nothing."""
        log = {}
        log.update(self.reward_manager.log())
        log.update(self.termination_manager.log())
        log.update(self.command_manager.log())
        log["Episode/unstable_worlds_total"] = self.unstable_count.float()
        return log

    def reset(self, worlds: torch.Tensor | None = None, episode_ended: bool = True):
        """Reset worlds outside the step, as a done does inside it: curriculum, reset events and
        managers, then new commands and fresh observations. ``worlds`` is a boolean mask or a
        tensor of world indices (every world when None); ``episode_ended=False`` resets without
        ending an episode (no curriculum update, no episode logs). Returns (obs, extras) like
        Isaac Lab's ``reset``; a boolean mask costs no host-device sync."""
        mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device) if worlds is None else worlds
        mask = torch.as_tensor(mask, device=self.device)
        if mask.dtype != torch.bool:
            ids = mask.long().flatten()
            if ids.numel() and not bool(((ids >= 0) & (ids < self.num_envs)).all()):
                raise IndexError(f"world indices must lie in [0, {self.num_envs}), got {ids.tolist()}")
            mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device).index_fill_(0, ids, True)
        elif mask.shape != (self.num_envs,):
            raise ValueError(f"a world mask has shape ({self.num_envs},), got {tuple(mask.shape)}")
        log = self._reset(mask, episode_ended)
        self.command_manager.resample(mask)
        self.obs_buf = self.observation_manager.compute()
        self.extras = {"log": log}
        return self.obs_buf, self.extras

    def _reset(self, mask: torch.Tensor, episode_ended: bool = True) -> dict[str, torch.Tensor]:
        """Reset the worlds in ``mask``: curriculum first (it reads the finished episode).

        ``episode_ended`` is False only for the start-up reset, which ends no episode."""
        log = self.curriculum_manager.compute(mask) if episode_ended else {}
        qpos = self.sim.home_qpos_t.expand(self.num_envs, -1).clone()
        qvel = torch.zeros_like(self.sim.qvel)
        self.reset_qpos, self.reset_qvel = qpos, qvel
        self.event_manager.apply("reset", mask)  # reset events may write reset_qpos / reset_qvel
        ctrl = self.reset_qpos[:, self.sim.joint_qpos_slice()]
        self.sim.reset(mask, qpos=self.reset_qpos, qvel=self.reset_qvel, ctrl=ctrl)
        self.state.update()
        masked_assign(self.reset_base_pos_w, mask, self.state.base_pos_w)
        masked_assign(self.reset_base_quat_w, mask, self.state.base_quat_w)
        masked_assign(self.reset_joint_pos, mask, self.state.joint_pos)
        self.reward_manager.reset(mask, episode_ended)
        self.termination_manager.reset(mask, episode_ended)
        self.action_manager.reset(mask)
        self.command_manager.reset(mask)
        self.observation_manager.reset(mask)
        self.event_manager.reset(mask)
        self.episode_length_buf.masked_fill_(mask, 0)
        return log

    # ------------------------------------------------------------------ helpers
    def get_observations(self) -> dict[str, torch.Tensor]:
        return self.obs_buf

    def set_training(self, training: bool) -> None:
        """Observation noise on in training, off in play (the current observation follows); reset
        terms for training only (``training_flag``) act at the resets after ``True``."""
        self.observation_manager.enable_noise = training
        self.training_flag.fill_(bool(training))
        self.obs_buf = self.observation_manager.compute()

    def command(self, name: str):
        """The command term ``name``. A name the config lacks (a term's ``command`` param) is a
        TermConfigError with the closest one, on the term's first call: eager, before the step is
        captured (a try costs the found name nothing)."""
        try:
            return self.command_manager.term(name)
        except KeyError:
            names = list(self.command_manager.terms)
            raise TermConfigError(f"no command term {name!r}{closest(str(name), names)} "
                                  f"(commands: {', '.join(names) or 'none'})") from None

    def state_dict(self) -> dict:
        """What a checkpoint keeps of the env so that training resumes where it was."""
        return {"common_step_counter": self.common_step_counter,
                "curriculum": self.curriculum_manager.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.common_step_counter = int(state.get("common_step_counter", 0))
        self.curriculum_manager.load_state_dict(state.get("curriculum", {}))
