"""Values out of their declared bounds are refused before anything is built: config fields
(``wbpose.config.check_bounds``), term params and intervals, the commands' own keys, and more
worlds than the memory holds. Every case runs the real command line and expects exit 2, its
one-line message and nothing written; none builds a simulation."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from typing import Annotated

import pytest

from conftest import ROOT, run_script
from wbpose.config import COUNT, POSITIVE, Bound, at_least, bounded, check_bounds, finite, positive
from wbpose.errors import ConfigError


def _refused(tmp_path, script, *args, message):
    out = run_script(script, *args, cwd=tmp_path, check=False)
    assert out.returncode == 2 and message in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []  # no run folder, no report


# ----------------------------------------------------------------------------- the walker


def _gain(env, gain: Annotated[float, POSITIVE] = 1.0, label: str = "") -> None:
    """A term function declaring a bound on one keyword."""


@dataclasses.dataclass
class _Term:
    func: object
    params: dict = dataclasses.field(default_factory=dict)
    mode: str = "reset"
    span: tuple[float, float] = bounded((0.0, 0.0), lambda cfg: Bound(low=0, low_open=True, ordered=True)
                                        if cfg.mode == "interval" else None)


@dataclasses.dataclass
class _Inner:
    steps: int = at_least(1, 4)
    dt: float = positive(0.01)
    scale: float | None = finite(None)
    anything: float = -3.0


@dataclasses.dataclass
class _Root:
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    terms: dict = dataclasses.field(default_factory=dict)
    share: float = bounded(0.5, Bound(low=0, high=1))
    level: int = bounded(-1, Bound(low=0, allow=(-1,)))


@dataclasses.dataclass
class _Sub(_Root):
    share: float = 0.25  # another default, the base class's rule


def _message(cfg, prefix="cfg"):
    with pytest.raises(ConfigError) as info:
        check_bounds(cfg, prefix)
    return str(info.value)


def test_check_bounds_walks_fields_dicts_and_term_params_naming_the_dotted_key():
    check_bounds(_Root(terms={"t": _Term(_gain, {"gain": 2.0}), "off": None}), "cfg")  # defaults and None pass
    assert _message(_Root(inner=_Inner(steps=0))) == "cfg.inner.steps=0: must be >= 1"
    assert _message(_Root(inner=_Inner(dt=-0.1))) == "cfg.inner.dt=-0.1: must be > 0"
    assert _message(_Root(inner=_Inner(dt=float("inf")))) == "cfg.inner.dt=inf: must be > 0"
    assert _message(_Root(inner=_Inner(scale=float("nan")))) == "cfg.inner.scale=nan: must be finite"
    check_bounds(_Root(inner=_Inner(anything=float("-inf"))))  # no bound declared: any value
    assert _message(_Root(share=1.5)) == "cfg.share=1.5: must be in [0, 1]"
    assert _message(_Sub(share=2.0)) == "cfg.share=2.0: must be in [0, 1]"  # kept through the subclass
    assert _message(_Root(level=-2)) == "cfg.level=-2: must be >= 0 (or -1)"
    check_bounds(_Root(level=-1))
    bad_param = _Root(terms={"t": _Term(_gain, {"gain": 0.0})})
    assert _message(bad_param) == "cfg.terms.t.params.gain=0.0: must be > 0"
    check_bounds(_Root(terms={"t": _Term(_gain, {"label": "x"})}))  # a keyword left at its default
    # a rule that depends on a sibling field: the span matters in the interval mode only
    check_bounds(_Root(terms={"t": _Term(_gain, mode="reset", span=(0.0, 0.0))}))
    interval = _Root(terms={"t": _Term(_gain, mode="interval", span=(3.0, 2.0))})
    assert _message(interval) == "cfg.terms.t.span=[3.0, 2.0]: must be [lo, hi] with lo <= hi, each > 0"
    assert _message({"a": [_Inner(steps=-1)]}, "") == "a[0].steps=-1: must be >= 1"


def test_bound_rules_read_as_written():
    assert COUNT.rule() == ">= 1" and POSITIVE.rule() == "> 0"
    assert Bound(low=0, high=180, low_open=True).rule() == "in (0, 180]"
    assert Bound(finite=False).allows(float("inf")) and not Bound(finite=False).allows(float("nan"))
    assert Bound(ordered=True, finite=False).allows((-float("inf"), 1.0))
    assert not Bound(ordered=True).allows([2.0, 1.0])
    assert COUNT.allows(None) and COUNT.allows("text")  # None means something; a type is another check's


def test_every_registered_tasks_defaults_are_within_their_bounds():
    from wbpose import tasks

    for name in tasks.names():
        spec = tasks.get(name)
        check_bounds({"env": spec.env_cfg(), "agent": spec.agent_cfg()})


def test_every_bound_of_a_command_is_one_of_its_keys_and_fits_its_default():
    from wbpose.apps import deploy, play, train

    sentinels = {"action_std"}  # 0.0: not given (train.py sets no std then)
    for module, defaults in ((train, train.EXTRA), (play, play.EXTRA), (deploy, deploy.DEFAULTS)):
        assert set(module.BOUNDS) <= set(defaults)
        for key, bound in module.BOUNDS.items():
            assert key in sentinels or bound.allows(defaults[key]), (module.__name__, key)


# ----------------------------------------------------------------------------- config fields


@pytest.mark.parametrize(("args", "message"), [
    (["agent.save_interval=0"], "agent.save_interval=0: must be >= 1"),
    (["agent.num_steps_per_env=0"], "agent.num_steps_per_env=0: must be >= 1"),
    (["agent.max_iterations=-3"], "agent.max_iterations=-3: must be >= 1"),
    (["agent.algorithm.num_mini_batches=0"], "agent.algorithm.num_mini_batches=0: must be >= 1"),
    (["agent.algorithm.learning_rate=.nan"], "agent.algorithm.learning_rate=nan: must be > 0"),
    (["agent.algorithm.gamma=1.5"], "agent.algorithm.gamma=1.5: must be in [0, 1]"),
    (["agent.algorithm.critic_learning_rate=0"], "agent.algorithm.critic_learning_rate=0.0: must be > 0"),
    (["agent.actor.init_std=-1"], "agent.actor.init_std=-1.0: must be > 0"),
    (["agent.schedule.every=0"], "agent.schedule.every=0: must be >= 1"),
    (["env.sim.decimation=0"], "env.sim.decimation=0: must be >= 1"),
    (["env.sim.timestep=0"], "env.sim.timestep=0.0: must be > 0"),
    (["env.sim.timestep=.inf"], "env.sim.timestep=inf: must be > 0"),
    (["env.sim.njmax=0"], "env.sim.njmax=0: must be >= 1"),
    (["env.sim.threads=-2"], "env.sim.threads=-2: must be >= 0"),
    (["env.episode_length_s=0"], "env.episode_length_s=0.0: must be > 0"),
    (["env.log_interval=0"], "env.log_interval=0: must be >= 1"),
    (["env.scene.num_envs=0"], "env.scene.num_envs=0: must be >= 1"),
])
def test_train_refuses_a_config_field_out_of_its_bound(tmp_path, args, message):
    _refused(tmp_path, "train.py", "task=pose_tracking_flat", "device=cpu", "log_root=logs", *args, message=message)


def test_a_rough_task_field_is_checked_too(tmp_path):
    _refused(tmp_path, "train.py", "task=pose_tracking", "device=cpu", "env.scene.terrain.num_rows=0",
             message="env.scene.terrain.num_rows=0: must be >= 1")


def test_a_saved_agent_yaml_out_of_bounds_is_refused(tmp_path):
    """config=<params folder>: a file's values go through the same check as the command line's."""
    folder = tmp_path.parent / f"{tmp_path.name}_params"
    folder.mkdir()
    (folder / "agent.yaml").write_text("save_interval: 0\n")
    _refused(tmp_path, "train.py", "task=pose_tracking_flat", "device=cpu", "log_root=logs", f"config={folder}",
             message="agent.save_interval=0: must be >= 1")


def test_train_exits_2_quickly_in_its_own_interpreter(tmp_path):
    start = time.monotonic()
    out = subprocess.run([sys.executable, str(ROOT / "train.py"), "task=pose_tracking_flat", "agent.save_interval=0"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "agent.save_interval=0: must be >= 1" in out.stderr, out.stderr[-2000:]
    assert time.monotonic() - start < 30
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- term params and intervals


@pytest.mark.parametrize(("args", "message"), [
    (["env.events.push_base.interval_range_s=[0,1]"],
     "env.events.push_base.interval_range_s=[0.0, 1.0]: must be [lo, hi] with lo <= hi, each > 0"),
    (["env.events.ee_impulse.interval_range_s=[4,3]"], "env.events.ee_impulse.interval_range_s=[4.0, 3.0]"),
    (["env.events.push_base.params.velocity=-1"], "env.events.push_base.params.velocity=-1.0: must be >= 0"),
    (["env.rewards.keypoint_tracking.params.std=0"], "env.rewards.keypoint_tracking.params.std=0.0: must be > 0"),
    (["env.rewards.joint_torque.weight=.nan"], "env.rewards.joint_torque.weight=nan: must be finite"),
    (["env.commands.ee_pose.params.resampling_time_s=0"],
     "env.commands.ee_pose.params.resampling_time_s=0.0: must be > 0"),
    (["env.commands.ee_pose.params.replay_buffer_size=0"],
     "env.commands.ee_pose.params.replay_buffer_size=0: must be >= 1"),
    (["env.observations.policy.terms.base_lin_vel.noise=-0.1"],
     "env.observations.policy.terms.base_lin_vel.noise=-0.1: must be >= 0"),
    (["env.actions.joint_pos.clip=[1,-1]"], "env.actions.joint_pos.clip=[1.0, -1.0]: must be [lo, hi] with lo <= hi"),
    (["env.curriculum.tracking_std.params.rate=2"], "env.curriculum.tracking_std.params.rate=2.0: must be in [0, 1]"),
    # a term added on the command line is checked against its function's bounds as well
    (["+env.rewards.legs.func=wbpose.envs.mdp.rewards:initial_leg_joints", "+env.rewards.legs.params.std=-1",
      "+env.rewards.legs.weight=0.4"],
     "env.rewards.legs.params.std=-1.0: must be > 0"),
])
def test_play_refuses_a_term_parameter_or_interval_out_of_its_bound(tmp_path, args, message):
    _refused(tmp_path, "play.py", "device=cpu", *args, message=message)


def test_a_rough_tasks_reset_term_parameter_is_checked(tmp_path):
    _refused(tmp_path, "train.py", "task=pose_tracking", "device=cpu", "env.events.reset_robot.params.per_cell=0",
             message="env.events.reset_robot.params.per_cell=0: must be >= 1")


# ----------------------------------------------------------------------------- the commands' own keys


@pytest.mark.parametrize(("script", "args", "message"), [
    ("play.py", ["device=cpu", "max_steps=-5"], "max_steps must be >= 0, got -5"),
    ("play.py", ["device=cpu", "episodes=0"], "episodes must be >= 1, got 0"),
    ("play.py", ["device=cpu", "level=-2"], "level must be >= 0 (or -1), got -2"),
    ("play.py", ["device=cpu", "video_steps=0"], "video_steps must be >= 1, got 0"),
    ("play.py", ["device=cpu", "num_envs=0"], "num_envs must be >= 1, got 0"),
    ("train.py", ["task=pose_tracking_flat", "critic_warmup=-1"], "critic_warmup must be >= 0, got -1"),
    ("train.py", ["task=pose_tracking_flat", "action_std=.nan"], "action_std must be > 0, got nan"),
    ("train.py", ["task=pose_tracking_flat", "max_iterations=0"], "max_iterations must be >= 1, got 0"),
    ("deploy.py", ["policy=p.pt", "num_targets=0"], "num_targets must be >= 1, got 0"),
    ("deploy.py", ["policy=p.pt", "hold_s=0"], "hold_s must be > 0, got 0.0"),
    ("deploy.py", ["policy=p.pt", "settle_s=-1"], "settle_s must be >= 0, got -1.0"),
    ("deploy.py", ["policy=p.pt", "episode_targets=-2"], "episode_targets must be >= 0 (or -1), got -2"),
    ("deploy.py", ["policy=p.pt", "integral_gain=-0.5"], "integral_gain must be >= 0 (or -1), got -0.5"),
    ("deploy.py", ["policy=p.pt", "seed=-1"], "seed must be >= 0, got -1"),
])
def test_a_commands_own_key_out_of_its_bound_is_refused(tmp_path, script, args, message):
    _refused(tmp_path, script, *args, message=message)


# ----------------------------------------------------------------------------- memory


@pytest.mark.parametrize(("script", "args"), [
    ("play.py", ["num_envs=100000000", "device=cpu"]),
    ("train.py", ["task=pose_tracking_flat", "num_envs=100000000", "device=cpu", "log_root=logs"]),
])
def test_more_worlds_than_the_memory_holds_are_refused_before_they_are_allocated(tmp_path, script, args):
    _refused(tmp_path, script, *args, message="num_envs=100000000 needs about ")
    out = run_script(script, *args, cwd=tmp_path, check=False)
    assert "GB available on cpu" in out.stderr


def test_the_memory_estimate_grows_with_the_worlds_and_their_contact_sizes(monkeypatch):
    from wbpose import tasks
    from wbpose.apps import common

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.device = "cpu"
    base = common.memory_needed(cfg)
    cfg.scene.num_envs *= 2
    assert common.memory_needed(cfg) > base
    bigger = common.memory_needed(cfg)
    cfg.sim.njmax *= 4
    assert common.memory_needed(cfg) > bigger
    monkeypatch.setattr(common, "memory_available", lambda device: bigger // 2)
    cfg.sim.njmax //= 4
    with pytest.raises(ConfigError, match=f"num_envs={cfg.scene.num_envs} needs about .* GB available on cpu"):
        common.check_memory(cfg)
    monkeypatch.setattr(common, "memory_available", lambda device: None)  # unknown: not refused
    common.check_memory(cfg)
