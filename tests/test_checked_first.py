"""Every place a command writes to and every file it reads is checked before the work: a bad one
exits 2, names the path or the field, writes nothing and builds no simulation.

The commands run as on the command line (conftest.run_script). Building an env is made to fail
the test outright (``make_env`` patched), and the reset-state cache ($WBPOSE_CACHE) and log
folders must not appear: a refusal that came only after the build would show in either.
"""

import json
import os
import shutil
from pathlib import Path

import pytest
import torch
from conftest import run_script

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "policies" / "pose_tracking_alma.pt"


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A work folder with its own reset-state cache; building an env there fails the test."""
    import wbpose.apps.play
    import wbpose.apps.train

    def no_env(cfg):
        raise AssertionError("an env was built before the bad input was refused")

    monkeypatch.setattr(wbpose.apps.train, "make_env", no_env)
    monkeypatch.setattr(wbpose.apps.play, "make_env", no_env)
    folder = tmp_path / "work"
    folder.mkdir()
    return folder


def refused(script, *args, cwd, message):
    """Run the command; it must exit 2 with ``message`` in its one-line error, and leave ``cwd``
    without a cache, a log folder or any other new file."""
    before = sorted(p.relative_to(cwd) for p in cwd.rglob("*"))
    env = {**os.environ, "WBPOSE_CACHE": str(cwd / "cache")}
    out = run_script(script, *args, cwd=cwd, env=env, check=False)
    assert out.returncode == 2, (out.stdout[-2000:], out.stderr[-2000:])
    assert message in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and out.stderr.startswith("error: ")
    assert sorted(p.relative_to(cwd) for p in cwd.rglob("*")) == before  # no cache, logs, report or probe left
    return out


# ----------------------------------------------------------------------------- outputs
def unwritable(kind: str, work: Path) -> Path:
    """A folder no file can be written in: under a file, read-only, or in /proc."""
    if kind == "under_a_file":
        (work / "a_file").write_text("x")
        return work / "a_file" / "sub"
    if kind == "read_only":
        folder = work / "read_only"
        folder.mkdir()
        folder.chmod(0o555)
        try:  # root writes through the mode bits: then nothing here is read-only to this process
            (folder / "probe").write_text("x")
        except OSError:
            return folder
        (folder / "probe").unlink()
        folder.chmod(0o755)
        pytest.skip("running as root: a folder's read-only mode does not stop its writes (the /proc case stands in)")
    assert kind == "proc"
    return Path("/proc") / "wbpose-no-such-place"


KINDS = ["under_a_file", "read_only", "proc"]
PLAY = ["play.py", f"policy={SHIPPED}", "task=pose_tracking", "device=cpu", "num_envs=2"]
DEPLOY = ["deploy.py", f"policy={SHIPPED}", "num_targets=1"]
OUTPUTS = [
    (["train.py", "task=pose_tracking", "device=cpu", "num_envs=2", "max_iterations=1"], "log_root={}/logs"),
    (PLAY, "report={}/r.json"),
    (PLAY + ["plot=true"], "plot_file={}/p.png"),
    (PLAY, "video_file={}/v.gif"),
    (DEPLOY, "report={}/r.json"),
    (["-m", "wbpose.tools.compare", "a=a.json", "b=b.json"], "json={}/c.json"),
    (["-m", "wbpose.tools.logs", "runs=run"], "json={}/t.json"),
    (["-m", "wbpose.tools.curve", "reports=r.json"], "json={}/c.json"),
    (["-m", "wbpose.tools.curve", "reports=r.json"], "out={}/c.png"),
    (["-m", "wbpose.tools.workspace", "num=10"], "out={}/w.npz"),
    (["-m", "wbpose.terrains", "export"], "out={}/t.obj"),
    (["-m", "wbpose.bench", "sim", "device=cpu"], "markdown={}/b.md"),
]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command, output", OUTPUTS, ids=[f"{c[0] if c[0] != '-m' else c[1]}:{o.split('=')[0]}"
                                                          for c, o in OUTPUTS])
def test_an_unwritable_output_is_refused_before_the_work(work, kind, command, output):
    place = output.format(unwritable(kind, work))
    refused(command[0], *command[1:], place, cwd=work, message=place)


@pytest.mark.parametrize("command", [PLAY, DEPLOY], ids=["play.py", "deploy.py"])
def test_the_default_report_place_is_checked_too(work, command):
    (work / "logs").write_text("not a folder")  # where logs/play/ and logs/deploy/ would go
    refused(command[0], *command[1:], cwd=work, message="logs is a file, not a folder")


def test_a_log_root_that_is_a_file_is_refused(work):
    (work / "a_file").write_text("x")
    refused("train.py", "task=pose_tracking", "device=cpu", "log_root=a_file", cwd=work,
            message="log_root=a_file is a file; name a folder")


def test_check_output_path_probes_the_folder_it_would_write_in(tmp_path, monkeypatch):
    from wbpose.errors import ConfigError
    from wbpose.io import check_output_dir, check_output_path

    assert check_output_path(tmp_path / "new" / "deeper" / "r.json") == tmp_path / "new" / "deeper" / "r.json"
    assert check_output_dir(tmp_path / "runs" / "a") == tmp_path / "runs" / "a"
    assert list(tmp_path.iterdir()) == []  # checking creates nothing, not even the folders
    with pytest.raises(ConfigError, match=r"report=/proc/x/r.json: cannot create a file in /proc"):
        check_output_path("/proc/x/r.json", "report")
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="is a file; name a folder"):
        check_output_dir(tmp_path / "f", "log_root")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_output_dir(tmp_path / "f" / "runs", "log_root")
    # what a read-only folder gives a process that is not root
    monkeypatch.setattr("wbpose.io.os.access", lambda path, mode: False)
    with pytest.raises(ConfigError, match=f"report={tmp_path}/r.json: cannot write in {tmp_path} "
                                          r"\(permission denied\)"):
        check_output_path(tmp_path / "r.json", "report")


# ----------------------------------------------------------------------------- inputs
@pytest.fixture
def files(work):
    """Bad input files in the work folder: a text file named .pt (alone, and beside a policy.json
    of another policy), a TorchScript policy given as a checkpoint, a checkpoint without what a
    resume needs, the shipped policy.json, the shipped policy with a policy.json of other joints
    and of other observation terms (a policy of another task, as far as train.py can tell)."""
    (work / "garbage.pt").write_text("not a model\n")
    shutil.copy(SHIPPED, work / "exported.pt")
    shutil.copy(SHIPPED.with_suffix(".json"), work / "exported.json")
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    for name, key, value in (("other_joints", "joint_names", meta["joint_names"][12:] + meta["joint_names"][:12]),
                             ("other_terms", "observation", {**meta["observation"],
                                                             "layout": meta["observation"]["layout"][::-1]})):
        shutil.copy(SHIPPED, work / f"{name}.pt")
        (work / f"{name}.json").write_text(json.dumps({**meta, key: value}))
    (work / "stale.pt").write_text("not the policy its json describes\n")
    shutil.copy(SHIPPED.with_suffix(".json"), work / "stale.json")
    run = work / "old_run"
    run.mkdir()
    torch.save({"actor_state_dict": {}, "iter": 1, "infos": {}}, run / "model_1.pt")
    return work


INPUTS = [
    (["play.py", "policy=garbage.pt"], "policy=garbage.pt: not a TorchScript policy"),
    (["play.py", "policy=exported.json"], "policy=exported.json is a policy's metadata, not the policy: pass "
                                          "the TorchScript file beside it (exported.pt)"),
    (["play.py", "checkpoint=garbage.pt"], "cannot load checkpoint garbage.pt: not a file torch.save wrote"),
    (["play.py", "checkpoint=exported.pt"], "cannot load checkpoint exported.pt: not a training checkpoint: an "
                                            "exported TorchScript policy"),
    (["deploy.py", "policy=garbage.pt"], "policy=garbage.pt: not a TorchScript policy"),
    (["play.py", "policy=stale.pt"], "stale.json describes another policy than stale.pt"),
    (["deploy.py", "policy=stale.pt"], "stale.json describes another policy than stale.pt"),
    (["deploy.py", "policy=exported.json"], "pass the TorchScript file beside it (exported.pt)"),
    (["play.py", "policy=old_run"], "policy=old_run is a folder; pass the exported TorchScript file"),
    (["deploy.py", "policy=old_run/model_1.pt"], "not a TorchScript policy (PytorchStreamReader failed locating file "
                                                 "constants.pkl: file not found); it is a training checkpoint: play "
                                                 "or resume it with checkpoint="),
    (["train.py", "task=pose_tracking", "init_policy=garbage.pt"], "init_policy=garbage.pt: not a TorchScript"),
    (["train.py", "task=pose_tracking", "init_policy=exported.json"], "init_policy=exported.json is a policy's "
                                                                      "metadata"),
    (["train.py", "task=pose_tracking", "init_policy=other_joints.pt"],
     "init_policy=other_joints.pt: its joints ['SH_ROT', "),
    (["train.py", "task=pose_tracking", "init_policy=other_terms.pt"],
     "init_policy=other_terms.pt: its observation terms (from other_terms.json) are not this task's: "
     "['keypoint_error', 'last_action', 'joint_pos', 'base_ang_vel', 'base_lin_vel', 'projected_gravity'] here "
     "['projected_gravity', 'base_lin_vel', 'base_ang_vel', 'joint_pos', 'last_action', 'keypoint_error']"),
    (["train.py", "task=pose_tracking", "checkpoint=garbage.pt"], "cannot load checkpoint garbage.pt"),
    (["train.py", "task=pose_tracking", "checkpoint=old_run/model_1.pt"],
     "cannot load checkpoint old_run/model_1.pt: not a training checkpoint of this runner (no critic_state_dict, "
     "optimizer_state_dict)"),
]


@pytest.mark.parametrize("command, message", INPUTS, ids=[" ".join(c[:1] + c[-1:]) for c, _ in INPUTS])
def test_a_bad_input_file_is_refused_before_the_env_is_built(files, command, message):
    refused(command[0], *command[1:], "device=cpu" if command[0] != "deploy.py" else "num_targets=1",
            cwd=files, message=message)


JOINT_NAMES = [
    (["train.py", "task=pose_tracking", "env.rewards.keypoint_tracking.params.command=ee_pos"],
     "env.rewards.keypoint_tracking.params.command: no command term 'ee_pos'; did you mean 'ee_pose'? "
     "(env.commands: ee_pose)"),
    (["train.py", "task=pose_tracking", "env.actions.joint_pos.joint_names=[.*_HAA,.*_HEF]"],
     "env.actions.joint_pos.joint_names: unknown joint '.*_HEF'"),
    (["train.py", "task=pose_tracking", "env.actions.joint_pos.joint_names=[LF_HAA,LF_HEF]"],
     "env.actions.joint_pos.joint_names: unknown joint 'LF_HEF'; did you mean 'LF_HFE'?"),
    (["train.py", "task=pose_tracking", "+env.rewards.arm_speed.func=wbpose.envs.mdp:JointVelL2",
      "+env.rewards.arm_speed.params.joints=[SH_ROT,WRIST1]", "+env.rewards.arm_speed.weight=-1e-3"],
     "env.rewards.arm_speed.params.joints: unknown joint 'WRIST1'; did you mean 'WRIST_1'?"),
    (["play.py", f"policy={SHIPPED}", "task=pose_tracking", "+env.rewards.stops.func=wbpose.envs.mdp:JointPosLimits",
      "+env.rewards.stops.params.joints=[ELBOW]", "env.rewards.stops.weight=-1"],
     "env.rewards.stops.params.joints: unknown joint 'ELBOW'"),
]


PLAY_GROUND = [
    (["play.py", f"policy={SHIPPED}", "task=pose_tracking", "terrain=stair_up"],
     "terrain 'stair_up' is not in this task's terrain (available: flat, obstacles, rough, slope, stairs_down, stairs_up)"),
    (["play.py", f"policy={SHIPPED}", "task=pose_tracking", "level=10"], "level 10 is out of range: the terrain has levels 0..9"),
    (["play.py", f"policy={SHIPPED}", "task=pose_tracking_flat", "level=1"],
     "level 1 is out of range: the terrain has levels 0..0"),
    (["play.py", "export=true"], "export=true exports a checkpoint=<run folder or model_<N>.pt>; with neither"),
    (["play.py", f"checkpoint={ROOT / 'policies/runs/pose_tracking/2026-12-15_17-02-29/model_19664.pt'}",
      "task=pose_tracking_flat"], "is of a run of task 'pose_tracking', which play.py plays with that run's config"),
]


@pytest.mark.parametrize("command, message", PLAY_GROUND,
                         ids=["terrain", "level", "level on a plane", "export", "another task's run"])
def test_a_ground_the_task_lacks_is_refused_before_its_reset_states_settle(work, command, message):
    refused(command[0], *command[1:], "device=cpu", cwd=work, message=message)


@pytest.mark.parametrize("command, message", JOINT_NAMES, ids=["command", "pattern", "action", "train reward", "play reward"])
def test_a_joint_name_the_robot_lacks_is_refused_before_the_env_is_built(work, command, message):
    """Before the reset states settle on every cell of the rough grid (minutes on a CPU)."""
    refused(command[0], *command[1:], "device=cpu", cwd=work, message=message)


AGENT_AND_TERMS = [
    (["train.py", "task=pose_tracking", "env.observations.critic=null"],
     "agent.obs_groups.critic: the env has no observation group 'critic' (env.observations: policy)"),
    (["train.py", "task=pose_tracking", "agent.obs_groups.critic=[privileged]"],
     "agent.obs_groups.critic: the env has no observation group 'privileged' (env.observations: policy, critic)"),
    (["play.py", f"policy={SHIPPED}", "task=pose_tracking", "agent.obs_groups.actor=[polcy]"],
     "agent.obs_groups.actor: the env has no observation group 'polcy'; did you mean 'policy'?"),
    (["train.py", "task=pose_tracking", "agent.obs_groups.critic=[]"], "agent.obs_groups.critic is empty"),
    (["train.py", "task=pose_tracking", "+env.rewards.arm_speed.func=wbpose.envs.mdp:JointVelL2"],
     "+env.rewards.arm_speed.func: a new term needs env.rewards.arm_speed.weight=<value> too"),
]


@pytest.mark.parametrize("command, message", AGENT_AND_TERMS,
                         ids=["group switched off", "group renamed", "play", "empty", "reward without weight"])
def test_an_observation_group_the_env_lacks_or_a_reward_without_weight_is_refused_before_the_build(
        work, command, message):
    """rsl_rl would refuse the group only once the env is built and its runner made."""
    refused(command[0], *command[1:], "device=cpu", cwd=work, message=message)


# ----------------------------------------------------------------------------- deploy: the contract
def bad_contract(work: Path, change, pt: Path = SHIPPED) -> Path:
    """The shipped policy under ``work/policy.pt`` with its policy.json changed by ``change``."""
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    change(meta)
    shutil.copy(pt, work / "policy.pt")
    (work / "policy.json").write_text(json.dumps(meta))
    return work / "policy.pt"


def _set(path: str, value):
    def change(meta):
        *parents, last = path.split(".")
        node = meta
        for key in parents:
            node = node[key]
        node[last] = value(node[last]) if callable(value) else value
    return change


CONTRACTS = [
    (_set("joint_names", lambda j: ["nope", *j[1:]]), "does not fit the policy: joint_names: Invalid name 'nope'"),
    (_set("joint_names", lambda j: j[:-1]), "default_joint_pos must be 17 finite numbers"),
    (_set("default_joint_pos", lambda q: q[:-1]), "default_joint_pos must be 18 finite numbers, one per joint of "
                                                 "joint_names; got 17 values"),
    (_set("action_scale", lambda s: [None, *s[1:]]), "action_scale must be 18 finite numbers"),
    (_set("effort_limit", lambda e: e + [1.0]), "effort_limit must be 18 finite numbers"),
    (_set("pd_gains.stiffness", lambda e: e[:12]), "pd_gains.stiffness must be 18 finite numbers"),
    (_set("num_actions", 12), "num_actions is 12 but joint_names has 18 joints"),
    (_set("decimation", 5), "decimation=5 but control_dt / sim_dt = 4"),
    (_set("observation.dim", 55), "observation.layout does not fill observation.dim=55 exactly once"),
    (_set("observation.layout", lambda rows: rows[:-1]), "observation.layout does not fill observation.dim=54"),
    (_set("observation.layout", lambda rows: [{**rows[0], "slice": [0, 4]}, *rows[1:]]),
     "observation.layout projected_gravity: slice [0, 4] holds 4 values; the term has 3"),
    (_set("observation.layout", lambda rows: [*rows[:-1], {**rows[-1], "name": "height_scan"}]),
     "observation terms this deployment does not know: ['height_scan']"),
    (_set("keypoints.offsets_ee", lambda k: k[:2]), "observation.layout keypoint_error: slice [45, 54] holds 9 "
                                                   "values; the term has 6"),
    # consistent in itself, but not the policy's input: its TorchScript runs once on zeros of this size
    (lambda m: (m["observation"].update(dim=57), m["observation"]["layout"].append(
        {"name": "base_ang_vel", "slice": [54, 57]})), "observation.dim=57 does not fit"),
]


@pytest.mark.parametrize("change, message", CONTRACTS, ids=[m[:40] for _, m in CONTRACTS])
def test_deploy_refuses_a_policy_json_that_does_not_fit_the_robot_or_the_policy(work, change, message):
    policy = bad_contract(work, change)
    refused("deploy.py", f"policy={policy}", "num_targets=1", "hold_s=0.1", cwd=work, message=message)


def test_deploy_refuses_a_policy_whose_actions_are_not_one_per_joint(work):
    from wbpose.export import quiet_torchscript_deprecation

    with quiet_torchscript_deprecation():
        net = torch.jit.script(torch.nn.Linear(54, 12))
    net.save(str(work / "small.pt"))
    policy = bad_contract(work, lambda m: m.pop("policy_sha256"), pt=work / "small.pt")
    (work / "small.pt").unlink()
    refused("deploy.py", f"policy={policy}", "num_targets=1", cwd=work,
            message="gives actions of shape (1, 12) for one observation; joint_names has 18 joints")


def test_deploy_refuses_an_actuator_that_drives_another_joint(alma):
    import numpy as np

    from wbpose.apps.deploy import Robot, check_robot_fits
    from wbpose.errors import ConfigError

    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    robot = Robot(Path(alma.mjcf), meta)
    check_robot_fits(robot, meta, Path(alma.mjcf))
    first, second = robot.actuators[:2]
    robot.model.actuator_trnid[[first, second], 0] = robot.model.actuator_trnid[[second, first], 0]
    with pytest.raises(ConfigError, match=f"its actuator '{meta['joint_names'][0]}' does not drive"):
        check_robot_fits(robot, meta, Path(alma.mjcf))
    assert np.all(robot.actuators >= 0)


# ----------------------------------------------------------------------------- deploy: the targets
TARGETS = [
    ("- {pos: [0.6, 0, 0.5], quat: [0, 0, 0, 0]}\n", "target 0: quat [0.0, 0.0, 0.0, 0.0] has norm 0"),
    ("- {pos: [0.6, 0, 0.5], quat: [1, 0, 0, 0]}\n- {pos: [0.6, 0, 0.5], quat: [1, 0, 0, 0.1]}\n",
     "target 1: quat [1.0, 0.0, 0.0, 0.1] has norm 1.00499"),
    ("- {pos: [0.6, 0, 0.5], quat: [2, 0, 0, 0]}\n", "has norm 2; write a unit quaternion (w, x, y, z)"),
    ("- {pos: [0.6, 0, 0.5], quat: [.nan, 0, 0, 0]}\n", "target 0: quat [nan, 0.0, 0.0, 0.0] is not finite"),
    ("- {pos: [0.6, 0, 0.5], quat: [1, .inf, 0, 0]}\n", "target 0: quat [1.0, inf, 0.0, 0.0] is not finite"),
    ("- {pos: [.nan, 0, 0.5], quat: [1, 0, 0, 0]}\n", "target 0: pos [nan, 0.0, 0.5] is not finite"),
    ('[{"pos": [0.6, 0, 0.5], "quat": [NaN, 0, 0, 0]}]\n', "target 0: quat [nan, 0.0, 0.0, 0.0] is not finite"),
    ('[{"pos": [0.6, 0, 0.5], "quat": [0, 0, 0, 1e-9]}]\n', "has norm 1e-09"),
    ("- {pos: [0.6, 0, 0.5], quat: [1, 0, 0]}\n", "every pos needs 3 numbers and every quat 4"),
]


@pytest.mark.parametrize("text, message", TARGETS, ids=[m[:30] for _, m in TARGETS])
def test_deploy_refuses_a_target_quaternion_that_is_not_a_unit_one(work, text, message):
    targets = work / ("targets.json" if text.startswith("[") else "targets.yaml")
    targets.write_text(text)
    out = refused("deploy.py", f"policy={SHIPPED}", f"targets={targets.name}", cwd=work, message=message)
    assert out.stderr.startswith(f"error: malformed targets file {targets.name}: ")


def test_a_target_quaternion_rounded_in_its_file_is_taken_and_normalised(tmp_path):
    import numpy as np

    from wbpose.apps.deploy import load_targets

    path = tmp_path / "t.yaml"
    path.write_text("- {pos: [0.6, 0, 0.5], quat: [0.7071, 0, 0.7071, 0]}\n")  # norm 0.99999
    ((pos, quat),) = load_targets(path)
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-12) and quat[0] == pytest.approx(quat[2])


def test_a_policy_without_its_json_is_played_with_a_note_of_the_task_it_is_played_as(work):
    """Nothing says what a bare .pt was trained on: play.py says which task's defaults it takes."""
    shutil.copy(SHIPPED, work / "bare.pt")
    out = refused("play.py", "policy=bare.pt", "terrain=nowhere", "device=cpu", cwd=work,
                  message="terrain 'nowhere' is not in this task's terrain")
    assert ("note: bare.json is not beside bare.pt: the policy is played on the defaults of task 'pose_tracking' "
            "(no integrator, no contact options of its training); task= names another") in out.stdout
    shutil.copy(SHIPPED.with_suffix(".json"), work / "bare.json")
    out = refused("play.py", "policy=bare.pt", "terrain=nowhere", "device=cpu", cwd=work, message="terrain 'nowhere'")
    assert "note:" not in out.stdout
