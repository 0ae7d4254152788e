"""Command-line overrides onto the task configs: valid, unknown, mistyped, and the round trip
through a run's params/env.yaml and agent.yaml."""

import re

import pytest

from wbpose import tasks
from wbpose.apps.common import build_configs
from wbpose.cli import parse_overrides
from wbpose.config import to_dict
from wbpose.errors import ConfigError
from wbpose.rl import dump_params

TASK = tasks.get("pose_tracking")
EXTRA = {"resume": False, "log_root": "logs"}


def build(*argv):
    return build_configs(TASK, parse_overrides(argv), EXTRA)


def test_values_are_parsed_as_yaml_and_land_where_they_belong():
    env, agent, own = build("num_envs=64", "seed=7", "env.episode_length_s=8", "agent.algorithm.learning_rate=3e-4",
                            "max_iterations=10", "resume=true", "env.rewards.keypoint_tracking.weight=2",
                            "env.commands.ee_pose.params.body_offset_z=[-0.2, 0.0]")
    assert env.scene.num_envs == 64 and env.seed == 7 and agent.seed == 7
    assert env.episode_length_s == 8.0 and isinstance(env.episode_length_s, float)
    assert agent.algorithm.learning_rate == pytest.approx(3e-4)
    assert agent.max_iterations == 10 and own["resume"] is True
    assert env.rewards["keypoint_tracking"].weight == 2.0
    assert env.commands["ee_pose"].params["body_offset_z"] == (-0.2, 0.0)


@pytest.mark.parametrize("arg, hint", [
    ("num_env=3", "num_envs"),
    ("env.episode_lenght_s=3", "episode_length_s"),
    ("agent.algorithm.learning_rat=1", "learning_rate"),
    ("env.rewards.keypoint_trackin.weight=1", "keypoint_tracking"),
])
def test_an_unknown_key_is_rejected_with_the_closest_valid_one(arg, hint):
    with pytest.raises(ConfigError, match=f"did you mean '{hint}'"):
        build(arg)


@pytest.mark.parametrize("arg, expected", [
    ("num_envs=many", "expected int"),
    ("env.episode_length_s=long", "expected float"),
    ("resume=maybe", "expected bool"),
    ("agent.actor.hidden_dims=5", "expected a list"),
])
def test_a_value_of_the_wrong_type_is_rejected(arg, expected):
    with pytest.raises(ConfigError, match=expected):
        build(arg)


def test_an_argument_without_equals_is_rejected():
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["num_envs"])


def test_an_integer_beyond_any_count_is_refused_when_parsed():
    with pytest.raises(ConfigError, match="num_envs: a number of 41 digits is too large"):
        parse_overrides(["num_envs=1" + "0" * 40])
    with pytest.raises(ConfigError, match="mass_range: a number of 30 digits"):
        parse_overrides(["env.events.ee_mass.params.mass_range=[0, 1" + "0" * 29 + "]"])
    with pytest.raises(ConfigError, match="a number of 19 digits is too large"):
        parse_overrides([f"seed={2 ** 63}"])
    with pytest.raises(ConfigError, match="params: a number of 25 digits"):
        parse_overrides(["params={a: [1, 1" + "0" * 24 + "]}"])
    assert parse_overrides([f"seed={2 ** 63 - 1}"]) == {"seed": 2 ** 63 - 1}


def test_a_malformed_yaml_value_is_refused_in_one_line():
    with pytest.raises(ConfigError) as refused:
        parse_overrides(["env.events.ee_mass.params.mass_range=[3.0,3.0"])
    assert "\n" not in str(refused.value)
    assert str(refused.value).startswith("env.events.ee_mass.params.mass_range: cannot parse value '[3.0,3.0' as YAML")


@pytest.mark.parametrize("args", [("num_envs=2", "env.scene.num_envs=4"), ("env.scene.num_envs=4", "num_envs=2"),
                                  ("device=cpu", "env.device=cuda")])
def test_a_shortcut_and_its_field_given_together_are_refused(args):
    shortcut = next(a for a in args if not a.startswith("env."))
    with pytest.raises(ConfigError, match=f"{shortcut.split('=')[0]}= and env\\..+= set the same field"):
        build(*args)


def test_resolved_configs_round_trip_through_params_files(tmp_path):
    env, agent, _ = build("num_envs=32", "env.episode_length_s=6", "agent.algorithm.gamma=0.98",
                          "env.rewards.action_rate.weight=-0.1")
    dump_params(tmp_path, env, agent)
    assert (tmp_path / "params" / "env.yaml").is_file() and (tmp_path / "params" / "agent.yaml").is_file()
    env2, agent2, _ = build(f"config={tmp_path / 'params'}")
    assert to_dict(env2) == to_dict(env)
    assert to_dict(agent2) == to_dict(agent)
    # a single file works too, and later arguments win over the file
    env3, _, _ = build(f"config={tmp_path / 'params' / 'env.yaml'}", "num_envs=8")
    assert env3.episode_length_s == 6 and env3.scene.num_envs == 8
    assert env3.rewards["action_rate"].func is env.rewards["action_rate"].func


def test_a_malformed_or_missing_config_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "env.yaml"
    bad.write_text("scene: [unclosed\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        build(f"config={bad}")
    with pytest.raises(ConfigError, match="not found"):
        build(f"config={tmp_path / 'nope.yaml'}")


def test_unknown_task_lists_the_registered_ones():
    with pytest.raises(KeyError, match="pose_tracking"):
        tasks.get("pose_trackin")


def test_each_randomisation_term_can_be_switched_off_from_the_command_line():
    env, _, _ = build("env.events.ee_mass=null", "env.events.push_base=null",
                      "env.observations.policy.enable_noise=false")
    assert env.events["ee_mass"] is None and env.events["push_base"] is None
    assert env.events["ee_impulse"] is not None
    assert env.observations["policy"].enable_noise is False


def test_a_term_function_can_be_swapped_from_the_command_line():
    from wbpose.tasks.pose_tracking.mdp.rewards import JointAccStepL2

    env, _, _ = build("env.rewards.joint_acc.func=wbpose.tasks.pose_tracking.mdp.rewards:JointAccStepL2",
                      "env.rewards.joint_acc.weight=-1e-6")
    assert env.rewards["joint_acc"].func is JointAccStepL2 and env.rewards["joint_acc"].weight == -1e-6
    with pytest.raises(ConfigError, match="cannot import"):
        build("env.rewards.joint_acc.func=wbpose.tasks.pose_tracking.mdp.rewards:NoSuchTerm")


RAMP = ("+env.curriculum.joint_acc_ramp.func=wbpose.managers:RewardWeightRamp",
        "env.curriculum.joint_acc_ramp.params={reward: joint_acc, start: 0.1, begin_steps: 10, end_steps: 20}")


def test_a_plus_key_adds_a_term_the_task_lacks_and_its_run_brings_it_back(tmp_path):
    from wbpose.managers import CurriculumTermCfg, RewardTermCfg, RewardWeightRamp
    from wbpose.tasks.pose_tracking.mdp.rewards import action_rate_l2

    env, agent, _ = build(*RAMP, "+env.rewards.smooth.func=wbpose.tasks.pose_tracking.mdp.rewards:action_rate_l2",
                          "env.rewards.smooth.weight=-0.2", "+env.events.push_base=null")
    ramp = env.curriculum["joint_acc_ramp"]
    assert type(ramp) is CurriculumTermCfg and ramp.func is RewardWeightRamp
    assert ramp.params == {"reward": "joint_acc", "start": 0.1, "begin_steps": 10, "end_steps": 20}
    smooth = env.rewards["smooth"]
    assert type(smooth) is RewardTermCfg and smooth.func is action_rate_l2 and smooth.weight == -0.2
    assert "tracking_std" in env.curriculum and env.events["push_base"] is None  # "+" on a plain key: as without
    # an added term switched off stays in the run's files as null
    env_off, _, _ = build(*RAMP, "env.rewards.smooth=null",
                          "+env.rewards.smooth.func=wbpose.tasks.pose_tracking.mdp.rewards:action_rate_l2",
                          "env.rewards.smooth.weight=-0.2")
    assert env_off.rewards["smooth"] is None
    # a run's params files bring the added terms back (play.py loads them with a checkpoint)
    for cfg, name in ((env, "a"), (env_off, "b")):
        dump_params(tmp_path / name, cfg, agent)
        again, _, _ = build(f"config={tmp_path / name / 'params'}")
        assert to_dict(again) == to_dict(cfg)


def test_a_plus_key_gives_an_existing_term_another_function_and_params_keeping_its_weight(tmp_path):
    from wbpose.tasks.pose_tracking.mdp.curriculum import TrackingStd

    env, agent, _ = build("+env.rewards.joint_acc.func=wbpose.tasks.pose_tracking.mdp.rewards:keypoint_tracking",
                          "env.rewards.joint_acc.params={std: 1e-1}")
    term, default = env.rewards["joint_acc"], build()[0].rewards["joint_acc"]
    assert term.func.__name__ == "keypoint_tracking" and term.weight == default.weight
    assert term.params == {"std": 0.1} and isinstance(term.params["std"], float)  # YAML 1.1 reads 1e-1 as a string
    dump_params(tmp_path, env, agent)
    again, _, _ = build(f"config={tmp_path / 'params'}")
    assert to_dict(again) == to_dict(env)
    assert env.curriculum["tracking_std"].func is TrackingStd


@pytest.mark.parametrize("args, hint", [
    # without "+", an unknown term name is a typo, not a new term
    (("env.rewards.joint_accc.func=wbpose.tasks.pose_tracking.mdp.rewards:JointAccStepL2",),
     "did you mean 'joint_acc'.*a new term: \\+env.rewards.joint_accc.func"),
    ((*RAMP, "env.curriculum.joint_acc_ramp.wieght=1.0"), "valid here"),
    ((*RAMP, "env.curriculum.joint_acc_ramp.params.strat=0.5"), "params do not fit .*RewardWeightRamp.*strat"),
    (("+env.curriculum.x.func=wbpose.managers:RewardWeightRamp",), "missing a required argument: 'reward'"),
    (("env.rewards.joint_acc.func=wbpose.managers:RewardWeightRamp",), "env.rewards.joint_acc.params do not fit"),
    (("+env.scene.foo.func=wbpose.managers:RewardWeightRamp",), "not a dict of terms"),
    # a new reward says its weight: a forgotten one must not default to a bonus
    (("+env.rewards.smooth.func=wbpose.tasks.pose_tracking.mdp.rewards:action_rate_l2",),
     r"^\+env.rewards.smooth.func: a new term needs env.rewards.smooth.weight=<value> too \(RewardTermCfg.weight "
     r"has no default\)$"),
    (("env.rewards.smoth.weight=-1",), r"a new term: \+env.rewards.smoth.func=module:name "
                                       r"\+env.rewards.smoth.weight=<value>\)$"),
    (("env.curriculum={}", *RAMP), "cannot also replace env.curriculum"),
])
def test_bad_added_or_swapped_terms_are_clear_errors(args, hint):
    with pytest.raises(ConfigError, match=hint):
        build(*args)


def _bare_dict_task():
    """The pose task as an outside task may declare it: term dicts annotated a bare ``dict``."""
    import dataclasses
    import types

    from wbpose.tasks.pose_tracking.env_cfg import PoseTrackingEnvCfg, command_terms, reward_terms

    @dataclasses.dataclass
    class BareDictEnvCfg(PoseTrackingEnvCfg):
        commands: dict = dataclasses.field(default_factory=command_terms)
        rewards: dict = dataclasses.field(default_factory=reward_terms)

    return types.SimpleNamespace(name="pose_tracking", env_cfg=BareDictEnvCfg, agent_cfg=TASK.agent_cfg)


def test_a_run_of_term_dicts_annotated_bare_dict_replays(tmp_path):
    """A run's params add every term back with '+' (play.py checkpoint=, resume=true): a bare
    ``dict`` field is a dict of terms by EnvCfg's annotation, or by the one class of its terms."""
    import dataclasses

    from wbpose.config import apply_overrides
    from wbpose.managers import RewardTermCfg

    task = _bare_dict_task()
    env, agent, _ = build_configs(task, parse_overrides([
        "+env.rewards.smooth.func=wbpose.tasks.pose_tracking.mdp.rewards:action_rate_l2",
        "+env.rewards.smooth.weight=-0.2", "env.commands.ee_pose.params.cube_size=0.25"]), EXTRA)
    assert type(env.rewards["smooth"]) is RewardTermCfg and env.rewards["smooth"].weight == -0.2
    dump_params(tmp_path, env, agent)
    again, _, _ = build_configs(task, parse_overrides([f"config={tmp_path / 'params'}", "resume=true"]), EXTRA)
    assert to_dict(again) == to_dict(env)

    @dataclasses.dataclass
    class Own:  # no base class that says what the dict holds: its terms' one class does
        rewards: dict = dataclasses.field(default_factory=lambda: {"a": RewardTermCfg(len, weight=1.0)})

    own = Own()
    apply_overrides({"x": own}, {"+x.rewards.b.func": "builtins:abs", "+x.rewards.b.weight": 2})
    assert type(own.rewards["b"]) is RewardTermCfg and own.rewards["b"].weight == 2.0


def test_a_term_dict_whose_term_class_nothing_tells_is_refused_as_the_task_is_loaded():
    """Several classes under a bare ``dict``: it would train, and its run would not replay."""
    import dataclasses

    from wbpose.config import apply_overrides
    from wbpose.managers import RewardTermCfg, TerminationTermCfg

    @dataclasses.dataclass
    class Mixed:
        terms: dict = dataclasses.field(default_factory=lambda: {"a": RewardTermCfg(len, weight=1.0),
                                                                 "b": TerminationTermCfg(len)})
        empty: dict = dataclasses.field(default_factory=dict)

    with pytest.raises(ConfigError, match=re.escape(
            "x.terms: annotate the field terms: dict[str, <term config class>] in Mixed (its terms are of several "
            "classes: RewardTermCfg, TerminationTermCfg); a run's params rebuild the terms they add by that class")):
        apply_overrides({"x": Mixed()}, {})
    mixed = Mixed()
    mixed.terms.pop("b")
    with pytest.raises(ConfigError, match=re.escape(
            "+x.empty.a.func: x.empty is not a dict of terms; '+' adds terms (to a dict field annotated "
            "dict[str, <term config class>], e.g. dict[str, RewardTermCfg])")):
        apply_overrides({"x": mixed}, {"+x.empty.a.func": "builtins:abs"})


@pytest.mark.parametrize("arg, expected", [
    ("env.events.ee_mass.params.mass_range=[1]", "expected 2 values"),  # by the function's annotation
    ("agent.actor.hidden_dims=[64,a]", r"hidden_dims\[1\]: expected int"),
    ("env.observations.policy.terms.joint_pos.clip=5", "expected a list"),
    ("env.scene.robot=alma2", "unknown robot 'alma2'; did you mean 'alma'"),
    ("+env.events.payload.func=wbpose.tasks.pose_tracking.mdp.events:RandomizeEEMass "
     "+env.events.payload.params.mass_range=[0,1,2]", "payload.params.mass_range: expected 2 values"),  # a new term
])
def test_values_are_checked_against_the_annotations(arg, expected):
    with pytest.raises(ConfigError, match=expected):
        build(*arg.split(" "))


def test_annotations_convert_and_a_flat_task_takes_no_terrain_name():
    env, agent, _ = build("agent.actor.hidden_dims=[64, 32]", "env.observations.policy.terms.joint_pos.clip=[-5, 5]",
                          "agent.critic.init_std=0.3")
    assert agent.actor.hidden_dims == (64, 32)
    assert env.observations["policy"].terms["joint_pos"].clip == (-5.0, 5.0)
    assert agent.critic.init_std == 0.3
    flat = tasks.get("pose_tracking_flat")
    with pytest.raises(ConfigError, match="expected null or TerrainCfg"):
        build_configs(flat, parse_overrides(["env.scene.terrain=stairs"]), EXTRA)
    assert build_configs(flat, parse_overrides(["env.scene.terrain=null"]), EXTRA)[0].scene.terrain is None


def test_an_unknown_activation_is_named_before_the_env_is_built():
    _, agent, _ = build("agent.actor.activation=relu6")
    with pytest.raises(ConfigError, match="agent.actor.activation=relu6"):
        agent.to_rsl_rl()


def test_atomic_writes_check_the_path_and_keep_the_old_file_on_failure(tmp_path):
    import os
    import stat

    from wbpose.io import atomic_path, atomic_write_text

    target = tmp_path / "report.json"
    atomic_write_text(target, "old")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o666 & ~mask  # what open() gives, not mkstemp's 0600
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["report.json"]
    with pytest.raises(ConfigError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        atomic_write_text(target / "sub.json", "x")


def test_reports_of_no_commands_are_valid_json():
    import json
    import math

    from wbpose.utils.stats import json_ready, percentiles

    empty = {"commands": 0, "position_error_window_cm": percentiles([])}
    assert math.isnan(empty["position_error_window_cm"]["mean"])
    text = json.dumps(json_ready(empty), allow_nan=False)
    assert json.loads(text)["position_error_window_cm"] == {"mean": None, "median": None, "p90": None}


@pytest.mark.parametrize("argv, hint", [
    (["--worlds", "1024"], "write worlds=1024 (arguments are key=value)"),
    (["--worlds=1024"], "write worlds=1024 (arguments are key=value)"),
    (["task=x", "--worlds", "1024", "4096", "--cell-size", "4"], "write worlds=[1024,4096] cell_size=4 ("),
    (["--level", "-1"], "write level=-1 ("),
    (["--resume"], "write resume=<value> ("),
])
def test_a_flag_style_argument_is_answered_with_its_key_value_form(argv, hint):
    with pytest.raises(ConfigError) as info:
        parse_overrides(argv)
    assert hint in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("script", ["train.py", "play.py", "deploy.py"])
def test_every_command_answers_a_flag_with_exit_2_and_one_line(script, tmp_path):
    from conftest import run_script

    out = run_script(script, "--num_envs", "16", "task=pose_tracking", cwd=tmp_path, check=False)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == "error: write num_envs=16 (arguments are key=value)\n"


@pytest.mark.slow
def test_the_benchmarks_and_the_terrain_export_answer_a_flag_in_a_new_interpreter_likewise(tmp_path):
    import subprocess
    import sys

    for module, args, hint in (("wbpose.bench", ["sim", "--worlds", "1024"], "write worlds=1024"),
                               ("wbpose.terrains", ["export", "--out", "t.obj"], "write out=t.obj")):
        out = subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=120,
                             cwd=tmp_path)
        assert out.returncode == 2, (module, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert lines[-1] == f"error: {hint} (arguments are key=value)" and "Traceback" not in out.stderr
    assert not (tmp_path / "t.obj").exists()


def test_library_functions_raise_config_error_not_system_exit(tmp_path):
    from wbpose.config import apply_overrides
    from wbpose.export import load_policy_metadata
    from wbpose.io import check_output_path, load_yaml
    from wbpose.managers.base import TermConfigError
    from wbpose.rl import resolve_checkpoint
    from wbpose.terrains.__main__ import main as terrains_main

    assert issubclass(ConfigError, ValueError) and issubclass(TermConfigError, ConfigError)
    env = TASK.env_cfg()
    calls = [
        (lambda: apply_overrides({"env": env}, {"env.episode_lenght_s": 3}), "did you mean 'episode_length_s'"),
        (lambda: check_output_path(tmp_path), "is a folder"),
        (lambda: load_yaml(tmp_path / "none.yaml"), "config file not found"),
        (lambda: load_policy_metadata(tmp_path / "p.pt", required=True), "policy metadata not found"),
        (lambda: resolve_checkpoint("", tmp_path, "pose_tracking"), "no checkpoint of task 'pose_tracking'"),
        (lambda: terrains_main(["export", f"out={tmp_path / 't.txt'}"]), "must end in .obj"),
        (lambda: terrains_main(["export", "rows=2"]), "out=<mesh file> is required"),
    ]
    for call, message in calls:
        with pytest.raises(ConfigError, match=message):
            call()


def test_the_benchmarks_parse_key_value_arguments_before_anything_is_built():
    from wbpose.bench.__main__ import parse_arguments

    command, args, agent = parse_arguments(["ppo", "task=pose_tracking", "worlds=1024", "iterations=2", "device=cpu",
                                            "backend=mujoco", "agent.algorithm.num_mini_batches=2"])
    assert command == "ppo" and agent == {"algorithm.num_mini_batches": 2}
    assert args == {"task": ["pose_tracking"], "worlds": [1024], "iterations": 2, "device": "cpu", "markdown": "",
                    "backend": "mujoco", "bookkeeping": "device", "env": {}}
    assert parse_arguments(["ppo", "bookkeeping=rsl_rl"])[1]["bookkeeping"] == "rsl_rl"
    _, args, _ = parse_arguments(["env", "task=pose_tracking", "env.scene.terrain.geometry=primitives"])
    assert args["env"] == {"scene.terrain.geometry": "primitives"}
    _, args, _ = parse_arguments(["env", "worlds=[1024, 4096]"])
    assert args["task"] == ["pose_tracking_flat", "pose_tracking"] and args["worlds"] == [1024, 4096]
    _, args, _ = parse_arguments(["profile", "worlds=64"])
    assert args["task"] == "pose_tracking_flat" and args["worlds"] == 64 and args["steps"] is None
    _, args, _ = parse_arguments(["all", "markdown=bench.md"])
    assert args == {"worlds": None, "device": "", "markdown": "bench.md"}
    for argv, message in ((["sim", "worlds=0"], "worlds must be >= 1"),
                          (["sim", "worlds=[2, a]"], "expected a count or a list of counts"),
                          (["profile", "worlds=[1, 2]"], "worlds: expected a count, got"),
                          (["sim", "wolrds=2"], "did you mean 'worlds'"),
                          (["sim", "agent.algorithm.gamma=0.9"], "unknown argument 'agent.algorithm.gamma'"),
                          (["ppo", "agent.algorithm.gama=0.9"], "did you mean 'gamma'"),
                          (["env", "task=pose_tracking", "env.scene.terrain.geometri=primitives"], "did you mean 'geometry'"),
                          (["sim", "env.sim.decimation=2"], "unknown argument 'env.sim.decimation'"),
                          (["env", "task=nope"], "unknown task 'nope'"),
                          (["env", "backend=bullet"], "unknown physics backend 'bullet'"),
                          (["ppo", "bookkeeping=host"], "bookkeeping: expected one of device, rsl_rl"),
                          (["env", "bookkeeping=rsl_rl"], "unknown argument 'bookkeeping'"),
                          (["simm"], "did you mean 'sim'"),
                          ([], "name a benchmark")):
        with pytest.raises(ConfigError, match=message):
            parse_arguments(argv)


def test_tail_shares_count_the_errors_over_each_threshold():
    import math

    from wbpose.utils.stats import format_tail, tail_shares

    shares = tail_shares([0.5, 4.9, 5.0, 5.1, 19.0, 25.0, 300.0, 1.0])
    assert shares == {"over_5cm": 4 / 8, "over_20cm": 2 / 8}  # a threshold itself is not over it
    assert format_tail(shares) == "over 5 cm 50.0 %, over 20 cm 25.0 %"
    assert math.isnan(tail_shares([])["over_5cm"])


def test_the_exploration_schedule_is_a_function_of_the_iteration_alone():
    """The pose task's schedule: nothing before 3000, then no entropy bonus and a restart to 0.15
    at 3000, 4200, ..., 11400, the last 1200 before the run's end; off for the base agent. It is
    the runner's, not rsl_rl's: to_rsl_rl leaves it out."""
    from wbpose import tasks
    from wbpose.agents import AgentCfg

    agent = tasks.get("pose_tracking").agent_cfg()
    at = agent.schedule.at
    assert at(0) == at(2999) == (None, None)
    restarts = [i for i in range(agent.max_iterations) if at(i)[1] is not None]
    assert restarts == list(range(3000, 12600, 1200)) and agent.max_iterations - restarts[-1] == 1200
    assert {at(i) for i in restarts} == {(0.0, 0.15)} and at(3001) == at(12599) == (0.0, None)
    assert "schedule" not in agent.to_rsl_rl()
    assert AgentCfg().schedule.at(10**6) == (None, None)


def test_the_runner_warns_when_most_world_steps_of_an_iteration_were_unstable(capsys):
    """One line per iteration in which more than half the world steps reset as unstable; none
    for a few, none for the steps counted before (the count is the env's running total)."""
    import types

    import torch

    from wbpose.rl import Runner

    env = types.SimpleNamespace(unstable_count=torch.tensor(7))
    runner = types.SimpleNamespace(env=types.SimpleNamespace(env=env, num_envs=10), cfg={"num_steps_per_env": 4},
                                   _unstable_seen=7)
    for added, loud in ((3, False), (25, True), (20, False)):
        env.unstable_count += added
        Runner._warn_if_unstable(runner)
        assert ("WARNING: 25 of the last iteration's 40 world steps" in capsys.readouterr().out) == loud


def test_evaluations_leave_out_the_training_only_events_and_the_curricula():
    """play.py's env: no arm_start (a training-only term: left in, its draws would shift every
    evaluation command with the training's probability), the other events as they were."""
    from wbpose import tasks
    from wbpose.apps.common import for_evaluation

    cfg = tasks.get("pose_tracking").env_cfg()
    events = dict(cfg.events)
    assert events["arm_start"].params["probability"] > 0 and cfg.curriculum
    assert for_evaluation(cfg) is cfg and cfg.curriculum == {}
    assert set(cfg.events) == set(events) - {"arm_start"}
    assert all(cfg.events[k] is events[k] for k in cfg.events)


def test_warp_is_quiet_unless_asked_to_be_verbose():
    """Warp's banner and per-module load lines are off once wbpose.sim is imported (hundreds of
    lines a run); verbose=true / WBPOSE_VERBOSE=1 bring them back."""
    import os
    import subprocess
    import sys

    import warp as wp

    from wbpose.sim import warp_logging

    code = "import wbpose.sim, warp; print(warp.config.quiet, warp.config.log_level > warp.LOG_INFO)"
    env = {k: v for k, v in os.environ.items() if k != "WBPOSE_VERBOSE"}
    quiet = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    loud = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**env, "WBPOSE_VERBOSE": "1"}, check=True)
    assert quiet.stdout.split() == ["True", "True"] and loud.stdout.split() == ["False", "False"]
    was = (wp.config.quiet, wp.config.log_level)
    try:
        warp_logging(True)
        assert not wp.config.quiet and wp.config.log_level == wp.LOG_INFO
        warp_logging(False)
        assert wp.config.quiet and wp.config.log_level > wp.LOG_INFO
    finally:
        wp.config.quiet, wp.config.log_level = was


@pytest.mark.parametrize("arg, message", [
    ("env.sim.cone=nope", "env.sim: unknown friction cone 'nope'"),
    ("env.sim.backend=mujoco", "env.sim.backend: the benchmark sets it for every row; give backend= instead"),
    ("env.rewards.action_rate.weight=nan", "env.rewards.action_rate.weight=nan: must be finite"),
])
def test_a_benchmark_variant_is_checked_as_train_py_checks_its_config(arg, message):
    from wbpose.bench.__main__ import parse_arguments

    with pytest.raises(ConfigError, match=message):
        parse_arguments(["env", "task=pose_tracking_flat", "worlds=2", arg])
