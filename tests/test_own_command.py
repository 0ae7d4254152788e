"""A task of the user's own, with a command term of its own (a CommandTerm subclass with neither
``evaluation()`` nor ``export_metadata()``): it trains, play.py reports the figures every task has,
and its export names the command's class; a command term that lacks what the step calls is
refused by name when the env is built."""

import json
from types import SimpleNamespace

import pytest
import torch

from wbpose.managers import CommandTerm, CommandTermCfg, ObservationGroupCfg, ObservationTermCfg, RewardTermCfg


class BaseHeightCommand(CommandTerm):
    """A base height to stand at, drawn from ``height_range`` every ``resampling_time_s``."""

    def __init__(self, env, resampling_time_s: float = 1.0, height_range: tuple[float, float] = (0.45, 0.6)):
        super().__init__(env)
        self.resampling_time_s, self.height_range = resampling_time_s, tuple(height_range)
        self.height = torch.full((env.num_envs,), height_range[1], device=env.device)
        self.time = torch.zeros(env.num_envs, device=env.device)

    def update(self, dt: float) -> None:
        self.time += dt
        torch.ge(self.time, self.resampling_time_s, out=self.ended)

    def resample(self, mask: torch.Tensor) -> None:
        lo, hi = self.height_range
        drawn = lo + (hi - lo) * torch.rand(self.env.num_envs, device=self.env.device)
        self.height.copy_(torch.where(mask, drawn, self.height))
        self.time.masked_fill_(mask, 0.0)
        self.ended.logical_and_(~mask)


def height_error(env) -> torch.Tensor:
    return (env.command("height").height - env.state.base_pos_w[:, 2])[:, None]


def height_tracking(env, std: float = 0.1) -> torch.Tensor:
    return torch.exp(-height_error(env)[:, 0].abs() / std)


def own_env_cfg():
    from wbpose.tasks.pose_tracking import mdp
    from wbpose.tasks.pose_tracking.flat_env_cfg import PoseTrackingFlatEnvCfg

    cfg = PoseTrackingFlatEnvCfg()
    cfg.episode_length_s = 0.3
    cfg.commands = {"height": CommandTermCfg(BaseHeightCommand, params={"resampling_time_s": 0.2})}
    policy = {"base_ang_vel": ObservationTermCfg(mdp.base_ang_vel), "joint_pos": ObservationTermCfg(mdp.joint_pos_rel),
              "height_error": ObservationTermCfg(height_error)}
    cfg.observations = {"policy": ObservationGroupCfg(policy), "critic": ObservationGroupCfg(dict(policy))}
    cfg.rewards = {"height": RewardTermCfg(height_tracking, weight=1.0),
                   "action_rate": RewardTermCfg(mdp.action_rate_l2, weight=-0.01)}
    cfg.curriculum = {}
    cfg.events = {k: v for k, v in cfg.events.items() if k in ("reset_robot", "ee_mass")}
    return cfg


@pytest.fixture
def own_task():
    from wbpose import tasks
    from wbpose.tasks.pose_tracking.agent_cfg import PoseTrackingFlatAgentCfg

    spec = tasks.TaskSpec("own_height", own_env_cfg, PoseTrackingFlatAgentCfg, "a user's task")
    tasks.register(spec)
    yield spec
    tasks._REGISTRY.pop(spec.name, None)


def test_a_task_with_a_command_of_its_own_trains_plays_and_exports(own_task, tmp_path, monkeypatch):
    from wbpose.apps import play, train
    from wbpose.cli import run

    monkeypatch.chdir(tmp_path)
    assert run(train.main, ["task=own_height", "num_envs=4", "max_iterations=1", "device=cpu", "log_root=logs",
                            "agent.num_steps_per_env=8"]) == 0
    (run_dir,) = (tmp_path / "logs" / "own_height").iterdir()
    assert run(play.main, [f"checkpoint={run_dir}", "num_envs=4", "episodes=1", "device=cpu", "export=true",
                           f"report={tmp_path / 'r.json'}"]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["task"] == "own_height" and report["episodes"] == 4
    assert report["ends"] == {"time_out": 4 - report["failures"]} or report["failures"] > 0
    assert sum(report["ends"].values()) >= 4 and report["episode_length_s"]["median"] == pytest.approx(0.3, abs=0.03)
    # the return is the sum of the step rewards: the height term pays at most 1 x dt per step
    assert 0.0 < report["episode_return"]["mean"] <= 0.3 + 1e-6
    meta = json.loads((run_dir / "exported" / "policy.json").read_text())
    assert meta["task"] == "own_height" and meta["command"] == {"term": "test_own_command:BaseHeightCommand"}
    assert [row["name"] for row in meta["observation"]["layout"]] == ["base_ang_vel", "joint_pos", "height_error"]


def _fake_env(n: int = 3):
    return SimpleNamespace(num_envs=n, device="cpu")


class NoResample(CommandTerm):
    def update(self, dt):
        pass


class EndedAsFloats(BaseHeightCommand):
    def __init__(self, env):
        super().__init__(env)
        self.ended = torch.zeros(env.num_envs)


@pytest.mark.parametrize(("cls", "message"), [
    (NoResample, r"command term 'c' \(NoResample\) has no resample\(\)"),
    (EndedAsFloats, r"command term 'c' \(EndedAsFloats\): ended must be a bool tensor of shape \(3,\), one per "
                    r"world, got \(3,\) torch.float32"),
])
def test_a_command_term_that_lacks_what_the_step_calls_is_refused_by_name(cls, message):
    from wbpose.managers import CommandManager
    from wbpose.managers.base import TermConfigError

    with pytest.raises(TermConfigError, match=message):
        CommandManager({"c": CommandTermCfg(cls)}, _fake_env())


def test_the_base_command_term_starts_with_no_command_ended_and_no_log():
    term = NoResample(_fake_env(5))
    assert term.ended.dtype == torch.bool and term.ended.shape == (5,) and not term.ended.any()
    assert term.log() == {}
    with pytest.raises(NotImplementedError, match="NoResample.resample"):
        term.resample(torch.ones(5, dtype=torch.bool))

