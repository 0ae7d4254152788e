"""train.py -> play.py export -> the exported TorchScript alone, on the CPU.

The scripts run in this interpreter (conftest.run_script); the interrupted training and the
video run in new ones (tests/test_package.py runs the scripts themselves for their exit status)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from conftest import run_script as run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(flat_run):
    return flat_run


def copy_first_checkpoint(run_dir: Path, tmp_path: Path) -> Path:
    """A copy of the module's run (its params/ and model_1.pt) under tmp_path/logs, for a test
    that resumes it without touching the shared one."""
    import shutil

    copy = tmp_path / "logs" / "pose_tracking_flat" / run_dir.name
    shutil.copytree(run_dir / "params", copy / "params")
    (copy / "params" / "resumes.yaml").unlink(missing_ok=True)  # resumptions of the shared run, after model_1
    shutil.copy(run_dir / "model_1.pt", copy / "model_1.pt")
    return copy


def test_training_writes_checkpoints_and_resolved_configs(trained):
    _, run_dir = trained
    assert (run_dir / "model_1.pt").is_file()
    assert (run_dir / "params" / "env.yaml").is_file() and (run_dir / "params" / "agent.yaml").is_file()
    ckpt = torch.load(run_dir / "model_1.pt", weights_only=False)
    assert ckpt["iter"] == 1 and "env_state" in ckpt["infos"]
    assert not list(run_dir.glob(".model_*"))  # no temporary files left behind
    record = json.loads((run_dir / "startup.json").read_text())  # where the wait before iteration 1 went
    assert list(record["phases"]) == ["imports", "env build", "runner", "first rollout", "first update"]
    assert all(v >= 0 for v in record["phases"].values())
    assert record["seconds"] == pytest.approx(sum(record["phases"].values()), abs=0.1)


def test_play_exports_and_the_torchscript_alone_reproduces_the_policy(trained):
    work, run_dir = trained
    out = run("play.py", "task=pose_tracking_flat", "num_envs=4", "max_steps=205", "export=true", "device=cpu",
              "log_root=logs", cwd=work)
    assert "position_error_window_cm" in out.stdout
    report = json.loads((run_dir / "play_report.json").read_text())
    assert report["commands"] + report["failures"] > 0
    exported = run_dir / "exported"
    meta = json.loads((exported / "policy.json").read_text())
    assert meta["observation"]["dim"] == 54 and meta["num_actions"] == 18
    assert meta["joint_names"][0] == "LF_HAA" and meta["joint_names"][-1] == "WRIST_2"
    assert meta["observation"]["layout"][-1] == {**meta["observation"]["layout"][-1], "slice": [45, 54]}
    import onnx  # one file with its weights and policy.json's fields (tests/test_export.py checks the rest)

    onnx.checker.check_model(str(exported / "policy.onnx"), full_check=True)
    assert not list(exported.glob("*.data"))
    props = {p.key: p.value for p in onnx.load(str(exported / "policy.onnx")).metadata_props}
    assert json.loads(props["joint_names"]) == meta["joint_names"] and props["task"] == "pose_tracking_flat"

    # the checkpoint's actor, rebuilt with rsl_rl alone, against torch.jit.load alone
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    ckpt = torch.load(sorted(run_dir.glob("model_*.pt"))[-1], weights_only=False)
    obs = TensorDict({"policy": torch.randn(64, 54), "critic": torch.randn(64, 66)}, batch_size=[64])
    actor = MLPModel(obs, {"actor": ["policy"], "critic": ["critic"]}, "actor", 18, hidden_dims=[512, 256, 128],
                     activation="elu", obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0})
    actor.load_state_dict(ckpt["actor_state_dict"])
    actor.eval()
    from wbpose.export import quiet_torchscript_deprecation

    with quiet_torchscript_deprecation():
        jit = torch.jit.load(str(exported / "policy.pt"))
    with torch.no_grad():
        torch.testing.assert_close(jit(obs["policy"]), actor(obs), atol=1e-5, rtol=1e-5)


def test_resume_continues_the_run_at_the_next_iteration(trained):
    work, run_dir = trained
    run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=3", "device=cpu", "log_root=logs",
        "resume=true", cwd=work)  # max_iterations is the run's total: iteration 2 alone
    assert (run_dir / "model_2.pt").is_file() and not (run_dir / "model_3.pt").exists()
    assert torch.load(run_dir / "model_2.pt", weights_only=False)["iter"] == 2


def test_a_run_resumes_on_the_host_physics_backend(trained, tmp_path):
    """backend=mujoco (C MuJoCo stepping on the CPU threads) trains the same task from the same
    checkpoint; device=cpu is implied."""
    import shutil

    work, run_dir = trained
    shutil.copytree(work / "logs", tmp_path / "logs")
    last_before = max(torch.load(p, weights_only=False)["iter"] for p in run_dir.glob("model_*.pt"))
    run("train.py", "task=pose_tracking_flat", "num_envs=8", f"max_iterations={last_before + 2}", "log_root=logs",
        "resume=true", "backend=mujoco", cwd=tmp_path)
    resumed = sorted((tmp_path / "logs").glob(f"*/{run_dir.name}/model_*.pt"))
    last = max(torch.load(p, weights_only=False)["iter"] for p in resumed)
    assert last == last_before + 1


def test_a_resumed_run_starts_its_worlds_at_random_episode_lengths(trained, tmp_path):
    """resume= draws each world's episode clock at random, as a new run does: episodes of 30 steps
    (0.6 s) time out within the first iteration's 24 steps in most worlds, where 24 steps from a
    common start would end none of them by time (the episode logs sampled at every step)."""
    from wbpose.tools.logs import read_scalars

    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=3", "device=cpu", "log_root=logs",
        "resume=true", "env.episode_length_s=0.6", "env.log_interval=1", cwd=tmp_path)
    time_outs = read_scalars(copy)["Episode_Termination/time_out"]
    assert time_outs[2] > 0.5, time_outs


def test_a_resumed_run_takes_a_set_action_std_and_records_it(trained, tmp_path):
    """action_std= after resume=: the loaded checkpoint's std replaced for every action (its
    first update moves it by about the learning rate), the change written into params/."""
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    before = torch.load(copy / "model_1.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"]
    assert before.min() > 0.3  # still near the 0.5 it started at
    out = run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=3", "device=cpu", "log_root=logs",
              "resume=true", "action_std=0.1", cwd=tmp_path)
    assert "action std set to 0.1" in out.stdout
    after = torch.load(copy / "model_2.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"]
    torch.testing.assert_close(after, torch.full_like(after, 0.1), atol=0.03, rtol=0)
    (record,) = yaml.safe_load((copy / "params" / "action_std.yaml").read_text())
    assert record["action_std"] == 0.1 and record["from_iteration"] == 2  # the first iteration it trains
    assert record["was"] == pytest.approx(before.tolist(), rel=1e-6)
    run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=4", "device=cpu", "log_root=logs",
        "resume=true", "action_std=0.2", cwd=tmp_path)  # a second chunk: its record is added, not swapped in
    first, second = yaml.safe_load((copy / "params" / "action_std.yaml").read_text())
    assert first == record and second["action_std"] == 0.2 and second["from_iteration"] == 3


def test_the_exploration_schedule_restarts_the_std_by_iteration_and_drops_the_entropy_bonus(trained, tmp_path):
    """agent.schedule: from iteration 2 on no entropy bonus, and the std set back to 0.1 at
    iterations 2 and 4 (each checkpoint within an update's step of 0.1 after a restart), left
    to the updates at 3; the run stops at max_iterations in total, and a finished run is refused."""
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    schedule = ["agent.schedule.start=2", "agent.schedule.every=2", "agent.schedule.action_std=0.1",
                "agent.schedule.entropy_coef=0", "agent.save_interval=1", "agent.algorithm.learning_rate=0.02"]
    out = run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=5", "device=cpu", "log_root=logs",
              "resume=true", *schedule, cwd=tmp_path)
    assert "iteration 2: entropy coefficient 0 (agent.schedule)" in out.stdout, out.stdout[-2000:]
    assert "iteration 2: action std set to 0.1" in out.stdout and "iteration 4: action std set to 0.1" in out.stdout
    assert "iteration 3: action std" not in out.stdout
    assert sorted(p.name for p in copy.glob("model_*.pt")) == [f"model_{i}.pt" for i in range(1, 5)]
    std = {i: torch.load(copy / f"model_{i}.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"]
           for i in range(1, 5)}
    assert std[1].min() > 0.3
    for i in (2, 4):  # Adam moves each std by at most about the learning rate per step, 20 steps an update
        torch.testing.assert_close(std[i], torch.full_like(std[i], 0.1), atol=0.02 * 20, rtol=0)
    assert not torch.allclose(std[3], std[2])  # between restarts the std is learned
    from wbpose.rl import training_time

    last = torch.load(copy / "model_4.pt", weights_only=False)
    first, resumed = last["infos"]["train_time"]  # the first run's segment, then this one's
    assert (first["from_iteration"], first["to_iteration"]) == (0, 1) and first["num_envs"] == 8
    assert (resumed["from_iteration"], resumed["to_iteration"]) == (2, 4) and resumed["device"] == "cpu"
    assert training_time(last) == {"cpu": pytest.approx(first["seconds"] + resumed["seconds"])}
    assert resumed["seconds"] > 0
    done = run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=5", "device=cpu",
               "log_root=logs", "resume=true", *schedule, cwd=tmp_path, check=False)
    assert done.returncode == 2 and "the run is complete" in done.stderr, done.stderr[-2000:]


@pytest.mark.parametrize(("args", "message"), [
    (["agent.schedule.start=0", "agent.schedule.every=0"], "agent.schedule.every=0: must be >= 1"),
    (["agent.schedule.start=0", "agent.schedule.action_std=0"], "agent.schedule.action_std=0"),
    (["agent.schedule.start=0", "agent.actor.min_std=0.2"], "below agent.actor.min_std=0.2"),
])
def test_a_bad_schedule_is_refused_before_training(tmp_path, args, message):
    out = run("train.py", "task=pose_tracking_flat", "num_envs=2", "max_iterations=1", "device=cpu", "log_root=logs",
              *args, cwd=tmp_path, check=False)
    assert out.returncode == 2 and message in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "logs").exists()


def test_a_resumed_run_trains_with_its_recorded_config_and_appends_each_resumption(trained, tmp_path, monkeypatch):
    """resume=: the run's params/ are the config (here its save_interval of 1, which the task's
    default of 50 is not), the command line's keys go on top, the record stays byte for byte and
    each resumption is appended to params/resumes.yaml; run_config=false takes the defaults. A
    chunk that shared its card (WBPOSE_CONCURRENT_RUNS, an A/B) says so in its time record."""
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    agent = yaml.safe_load((copy / "params" / "agent.yaml").read_text())
    agent["save_interval"] = 1
    (copy / "params" / "agent.yaml").write_text(yaml.safe_dump(agent, sort_keys=False))
    record = {p.name: p.read_bytes() for p in (copy / "params").iterdir()}
    run("train.py", "task=pose_tracking_flat", "max_iterations=4", "device=cpu", "log_root=logs", "resume=true",
        "env.rewards.keypoint_tracking.weight=2", cwd=tmp_path)  # num_envs=8 from the record
    assert sorted(p.name for p in copy.glob("model_*.pt")) == ["model_1.pt", "model_2.pt", "model_3.pt"]
    segment = torch.load(copy / "model_3.pt", weights_only=False)["infos"]["train_time"][-1]
    assert segment["num_envs"] == 8 and "concurrent_runs" not in segment
    assert {p.name: p.read_bytes() for p in (copy / "params").iterdir() if p.name in record} == record
    monkeypatch.setenv("WBPOSE_CONCURRENT_RUNS", "2")
    run("train.py", "task=pose_tracking_flat", "num_envs=4", "max_iterations=6", "device=cpu", "log_root=logs",
        "resume=true", "run_config=false", cwd=tmp_path)  # the default save_interval: the last iteration alone
    assert torch.load(copy / "model_5.pt", weights_only=False)["infos"]["train_time"][-1]["concurrent_runs"] == 2
    assert sorted(p.name for p in copy.glob("model_*.pt"))[-2:] == ["model_3.pt", "model_5.pt"]
    first, second = yaml.safe_load((copy / "params" / "resumes.yaml").read_text())
    assert first == {"from_iteration": 2, "checkpoint": "model_1.pt", "run_config": True, "overrides": {
        "task": "pose_tracking_flat", "max_iterations": 4, "device": "cpu", "env.rewards.keypoint_tracking.weight": 2}}
    assert second["from_iteration"] == 4 and second["run_config"] is False and second["overrides"]["num_envs"] == 4


def test_a_checkpoint_of_another_task_is_refused_unless_asked_for(trained, tmp_path):
    _, run_dir = trained
    out = run("train.py", "task=pose_tracking", f"checkpoint={run_dir / 'model_1.pt'}", "max_iterations=9",
              "device=cpu", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "is a run of 'pose_tracking_flat'" in out.stderr, out.stderr[-2000:]
    assert "other_task=true" in out.stderr and not (tmp_path / "logs").exists()


def test_an_interrupt_before_the_first_iteration_saves_nothing(trained, tmp_path, monkeypatch):
    """Interrupted before any update of this process (a signal at the first step), a resumed run
    writes no checkpoint: one would carry the loaded weights under the next iteration's number."""
    from wbpose.envs.rsl_rl import RslRlVecEnv

    def interrupted(self, actions):
        raise KeyboardInterrupt("signal 15")

    monkeypatch.setattr(RslRlVecEnv, "step", interrupted)
    monkeypatch.setenv("WBPOSE_TEST_SUBPROCESS", "")
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    out = run("train.py", "task=pose_tracking_flat", "max_iterations=9", "device=cpu", "log_root=logs",
              "resume=true", cwd=tmp_path, check=False)
    assert out.returncode == 130 and "nothing new to save" in out.stdout, out.stdout[-2000:]
    assert sorted(p.name for p in copy.glob("model_*.pt")) == ["model_1.pt"]


def test_a_temporary_file_of_an_interrupted_write_is_removed_at_the_next_start(trained, tmp_path):
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    (copy / ".model_2.k3j_x9a1.pt").write_bytes(b"half a checkpoint")
    out = run("train.py", "task=pose_tracking_flat", "max_iterations=3", "device=cpu", "log_root=logs",
              "resume=true", cwd=tmp_path)
    assert "removed" in out.stdout and not list(copy.glob(".model_*"))
    assert (copy / "model_2.pt").is_file()


def test_a_resumed_run_warms_its_critic_first_and_records_it(trained, tmp_path):
    """critic_warmup= after resume= (a changed reward): the first iteration trains the critic
    alone, at agent.algorithm.learning_rate, the next both; the warm-up written into params/."""
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    out = run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=4", "device=cpu", "log_root=logs",
              "resume=true", "critic_warmup=1", "agent.save_interval=1", "agent.algorithm.learning_rate=2e-3",
              cwd=tmp_path)
    assert "the critic alone trains for the first 1 iterations, at learning rate 0.002" in out.stdout
    ck = [torch.load(copy / f"model_{i}.pt", weights_only=False) for i in (1, 2, 3)]
    for k, v in ck[0]["actor_state_dict"].items():
        if not k.startswith("obs_normalizer"):  # the normaliser follows the data
            torch.testing.assert_close(ck[1]["actor_state_dict"][k], v, rtol=0, atol=0)
    assert not torch.equal(ck[0]["critic_state_dict"]["mlp.0.weight"], ck[1]["critic_state_dict"]["mlp.0.weight"])
    assert not torch.equal(ck[1]["actor_state_dict"]["mlp.0.weight"], ck[2]["actor_state_dict"]["mlp.0.weight"])
    (record,) = yaml.safe_load((copy / "params" / "warmup.yaml").read_text())
    assert record == {"critic_warmup": 1, "from_iteration": 2, "critic_lr": 2e-3}


@pytest.mark.parametrize(("args", "message"), [
    (["action_std=0"], "action_std must be > 0"),
    (["action_std=-0.1"], "action_std must be > 0"),
    (["action_std=0.1", "agent.actor.init_std=0.2"], "pass one"),
    (["action_std=lots"], "action_std"),
    (["env.events.arm_start.params.probability=2"], "term 'arm_start' (RandomArmStart): probability must be in [0, 1]"),
])
def test_train_refuses_a_bad_action_std_or_term_parameter_with_exit_2(tmp_path, args, message):
    out = run("train.py", "task=pose_tracking_flat", "num_envs=2", "max_iterations=1", "device=cpu", "log_root=logs",
              *args, cwd=tmp_path, check=False)
    assert out.returncode == 2 and message in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("text", ["action_std: 0.1\n", "- {action_std: 0.1\n"])
def test_a_malformed_action_std_record_is_refused_not_replaced(trained, tmp_path, text):
    _, run_dir = trained
    copy = copy_first_checkpoint(run_dir, tmp_path)
    (copy / "params" / "action_std.yaml").write_text(text)
    out = run("train.py", "task=pose_tracking_flat", "num_envs=2", "max_iterations=3", "device=cpu", "log_root=logs",
              "resume=true", "action_std=0.1", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "action_std.yaml" in out.stderr and "fix or move it" in out.stderr, out.stderr[-2000:]
    assert (copy / "params" / "action_std.yaml").read_text() == text
    assert sorted(p.name for p in copy.glob("model_*.pt")) == ["model_1.pt"]


def test_set_action_std_replaces_every_std_and_refuses_what_the_actor_cannot_take():
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    from wbpose.rl import action_std, set_action_std

    obs = TensorDict({"policy": torch.zeros(1, 5)}, batch_size=[1])
    for kind in ("scalar", "log"):
        actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 3, hidden_dims=[8],
                         distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.5, "std_type": kind})
        assert set_action_std(actor, 0.1) == pytest.approx([0.5] * 3)
        assert action_std(actor) == pytest.approx([0.1] * 3)
        with pytest.raises(ValueError, match="std range"):
            set_action_std(actor, 1e7)
    plain = MLPModel(obs, {"actor": ["policy"]}, "actor", 3, hidden_dims=[8])
    with pytest.raises(ValueError, match="no Gaussian std"):
        set_action_std(plain, 0.1)


def test_a_refused_resume_leaves_the_run_as_it_was(trained):
    work, run_dir = trained
    before = {p: p.read_bytes() for p in (run_dir / "params").iterdir()}
    checkpoints = sorted(run_dir.glob("model_*.pt"))
    out = run("train.py", "task=pose_tracking_flat", "num_envs=4", "max_iterations=100", "device=cpu", "log_root=logs",
              "resume=true", "agent.critic.hidden_dims=[64]", cwd=work, check=False)
    assert out.returncode == 2 and "cannot load checkpoint" in out.stderr, out.stderr[-2000:]
    assert "do not fit this config" in out.stderr  # says why, not only torch's shape list
    assert {p: p.read_bytes() for p in (run_dir / "params").iterdir()} == before  # num_envs=4 not written
    assert sorted(run_dir.glob("model_*.pt")) == checkpoints


def test_a_checkpoint_plays_after_the_critic_inputs_changed(trained, tmp_path):
    """Playing needs the actor only: a run whose critic saw fewer values still plays."""
    import shutil

    work, run_dir = trained
    old = tmp_path / "logs" / "pose_tracking_flat" / run_dir.name
    shutil.copytree(run_dir / "params", old / "params")
    ckpt = torch.load(sorted(run_dir.glob("model_*.pt"))[0], weights_only=False)
    critic = ckpt["critic_state_dict"]
    for key in ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer._std", "mlp.0.weight"):
        critic[key] = critic[key][..., :-4].clone()  # as before command_phase + keypoint_best_dist
    torch.save(ckpt, old / "model_1.pt")
    out = run("play.py", f"checkpoint={old / 'model_1.pt'}", "num_envs=2", "max_steps=5", "device=cpu",
              f"report={tmp_path / 'r.json'}", cwd=work)
    assert "position_error_window_cm" in out.stdout and (tmp_path / "r.json").is_file()


def test_a_missing_checkpoint_is_a_clear_error(tmp_path):
    out = run("play.py", "checkpoint=nope/model_3.pt", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "checkpoint not found" in out.stderr
    nothing_shipped = tmp_path / "no_policies"
    nothing_shipped.mkdir()
    out = run("play.py", "log_root=empty", cwd=tmp_path, env={**os.environ, "WBPOSE_POLICIES": str(nothing_shipped)},
              check=False)
    assert out.returncode == 2 and "python train.py task=pose_tracking" in out.stderr


@pytest.mark.parametrize("args", [(), ("task=pose_tracking_flat",)], ids=["shipped", "policy="])
def test_play_takes_the_world_count_by_its_full_key_as_well(tmp_path, args):
    shipped = ROOT / "policies" / "pose_tracking_alma.pt"
    policy = () if not args else (f"policy={shipped}",)
    run("play.py", *policy, *args, "env.scene.num_envs=3", "max_steps=2", "device=cpu", f"report={tmp_path / 'r.json'}",
        cwd=tmp_path)
    assert json.loads((tmp_path / "r.json").read_text())["num_envs"] == 3


def test_play_with_no_arguments_plays_the_shipped_policy_on_its_own_world_count(tmp_path):
    from wbpose.apps.play import PLAY_NUM_ENVS, SHIPPED_EVAL

    assert SHIPPED_EVAL["num_envs"] != PLAY_NUM_ENVS  # else this test could not tell the two apart
    run("play.py", "max_steps=1", f"report={tmp_path / 'r.json'}", cwd=tmp_path)
    assert json.loads((tmp_path / "r.json").read_text())["num_envs"] == SHIPPED_EVAL["num_envs"]


def test_a_policy_of_another_task_is_refused_before_its_rollout(tmp_path):
    shipped = ROOT / "policies" / "pose_tracking_alma.pt"
    out = run("play.py", f"policy={shipped}", "task=locomotion_flat", "device=cpu", "num_envs=2", "episodes=1",
              cwd=tmp_path, check=False)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "(54 inputs, task 'pose_tracking') does not take task 'locomotion_flat''s observation of" in out.stderr


@pytest.mark.parametrize("script, args, message", [
    ("play.py", ["task=nope"], "unknown task 'nope'"),
    ("play.py", ["report=."], "is a folder"),
    ("play.py", ["plot=true", "plot_file=errors.xyz"], "must end in .png"),
    ("train.py", ["task=pose_tracking_flat", "max_iterations=0"], "max_iterations must be >= 1"),
    ("train.py", ["task=pose_tracking_flat", "run_name=../elsewhere"], "without path separators or '..'"),
    ("train.py", ["task=pose_tracking_flat", "seed=1", "seed=2"], "seed is given twice (seed=1 and seed=2)"),
    ("train.py", ["task=pose_tracking_flat", "config=."], "a folder without env.yaml or agent.yaml"),
    ("play.py", ["policy=policies/pose_tracking_alma.pt", "checkpoint=logs"], "policy= and checkpoint= both"),
    ("train.py", ["task=pose_tracking_flat", "agent.actor.activation=nope"], "Invalid activation"),
    # refused by the managers and terms while the env is built, before anything is written
    ("train.py", ["task=pose_tracking_flat", "env.curriculum.tracking_std.params.reward=nope"],
     "term 'tracking_std' (TrackingStd): no reward term 'nope'"),
    ("play.py", ["env.events.ee_mass.mode=foo"], "event 'ee_mass': mode 'foo' is not one of"),
    ("play.py", ["env.events.ee_mass.params.mass_range=[3,2]"], "mass_range must be [lo, hi] kg with lo <= hi"),
    ("train.py", ["task=pose_tracking_flat", "backend=jax"], "env.sim.backend: unknown physics backend 'jax'"),
    ("train.py", ["task=pose_tracking_flat", "env.sim.broadphase=bvh"], "env.sim.broadphase: unknown broadphase 'bvh'"),
    ("play.py", ["env.sim.cone=cubic"], "env.sim: unknown friction cone 'cubic'; choose from pyramidal, elliptic"),
    ("play.py", ["suite=transition"], "unknown suite 'transition'; did you mean 'transitions'?"),
    ("play.py", ["suite=transitions", "num_envs=4"], "sets the worlds itself (suite_moves=<episodes per move>); drop "
                                                     "num_envs"),
    ("play.py", ["suite_moves=3"], "suite_moves= goes with suite=transitions"),
])
def test_bad_play_and_train_input_is_refused_before_any_work(tmp_path, script, args, message):
    out = run(script, "device=cpu", "log_root=logs", *args, cwd=tmp_path, check=False)
    assert out.returncode == 2 and message in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "logs").exists()  # no run folder, no report


def test_play_renders_a_video_and_plots_histograms_or_says_why_not(trained, tmp_path):
    work, run_dir = trained
    gif, png = tmp_path / "roll.gif", tmp_path / "errors.png"
    out = subprocess.run([sys.executable, str(ROOT / "play.py"), "task=pose_tracking_flat", "num_envs=2", "device=cpu",
                          "log_root=logs", "max_steps=30", "video=true", "video_steps=20", f"video_file={gif}",
                          "plot=true", f"plot_file={png}"], cwd=work, capture_output=True, text=True, timeout=600)
    if out.returncode == 2:  # a machine without offscreen OpenGL: the message says what to install
        assert "offscreen OpenGL" in out.stderr and "EGL" in out.stderr
        return
    assert out.returncode == 0, out.stderr[-3000:]
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 10 and im.size == (480, 360)
    assert png.stat().st_size > 1000


def test_a_video_file_of_another_kind_is_refused(trained):
    work, _ = trained
    out = run("play.py", "task=pose_tracking_flat", "num_envs=2", "device=cpu", "log_root=logs", "max_steps=2",
              "video=true", "video_file=x.avi", cwd=work, check=False)
    assert out.returncode == 2 and ("gif or .mp4" in out.stderr or "offscreen OpenGL" in out.stderr)


@pytest.fixture(scope="module")
def exported_run(exported_flat_run):
    return exported_flat_run


def test_play_without_a_policy_or_task_plays_the_shipped_policy_on_flat_ground(exported_run, tmp_path):
    import shutil

    work, run_dir = exported_run
    shipped = tmp_path / "policies"
    shipped.mkdir()
    for suffix in (".pt", ".json"):
        shutil.copy(run_dir / "exported" / f"policy{suffix}", shipped / f"pose_tracking_alma{suffix}")
    env = {**os.environ, "WBPOSE_POLICIES": str(shipped)}
    out = run("play.py", "device=cpu", "num_envs=2", "max_steps=10", f"report={tmp_path / 'r.json'}", cwd=tmp_path,
              env=env)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["task"] == "pose_tracking_flat" and report["policy"].endswith("pose_tracking_alma.pt")
    # what compare checks besides the protocol: the plane, the physics, the payload range
    assert (report["ground"], report["backend"]) == ("plane", "warp")
    assert report["mass_range"] == {"ee_mass": [0.0, 2.0]}
    assert "paper mean" in out.stdout


def test_play_of_a_checkpoint_alone_plays_the_task_it_was_trained_on(trained):
    work, run_dir = trained
    report = work / "alone.json"
    run("play.py", f"checkpoint={run_dir / 'model_1.pt'}", "num_envs=2", "max_steps=3", "device=cpu",
        f"report={report}", cwd=work)
    assert json.loads(report.read_text())["task"] == "pose_tracking_flat"


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_an_interrupted_training_saves_its_last_iteration(tmp_path, sig):
    import signal

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # as in a background job of a script: SIGINT ignored on entry (train.py installs its own handler)
    ignore_int = lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)  # noqa: E731
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), "task=pose_tracking_flat", "num_envs=4",
                             "max_iterations=1000", "device=cpu", "log_root=logs", "agent.save_interval=1000"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            preexec_fn=ignore_int)
    try:
        for line in proc.stdout:
            if "Learning iteration 2/" in line:
                break
        proc.send_signal(getattr(signal, sig))  # Ctrl-C, or what `timeout` sends at the end of a chunk
        rest, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, rest[-2000:]
    (run_dir,) = (tmp_path / "logs" / "pose_tracking_flat").iterdir()
    saved = sorted(int(p.stem.split("_")[1]) for p in run_dir.glob("model_*.pt"))
    assert saved[0] == 0 and saved[-1] >= 2  # rsl_rl saved iteration 0; the interrupt saved the last one
    assert "interrupted: saved" in rest


def test_a_stop_signal_that_lands_in_a_finaliser_still_ends_training_at_the_next_step(pose_env):
    """CI once saw SIGTERM's KeyboardInterrupt raised inside warp's array.__del__, where Python
    prints it and carries on; training then ran on past the 120 s the test above waits."""
    import signal

    import torch

    from wbpose.apps.train import stop_on_signals
    from wbpose.envs.rsl_rl import RslRlVecEnv

    vec = RslRlVecEnv(pose_env)
    before = signal.getsignal(signal.SIGTERM)

    class Finalised:
        def __del__(self):
            signal.raise_signal(signal.SIGTERM)  # its handler runs here, inside the finaliser

    actions = torch.zeros(vec.num_envs, vec.num_actions)
    with stop_on_signals(vec):
        vec.step(actions)  # no signal yet: steps as usual
        Finalised()
        assert vec.stop_signal == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            vec.step(actions)
        with pytest.raises(KeyboardInterrupt):  # a second signal stops at once
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_ship_writes_the_policy_with_its_evaluation(trained, tmp_path):
    import shutil

    work, run_dir = trained
    evals = tmp_path / "eval"
    evals.mkdir()
    run("play.py", f"checkpoint={run_dir}", "num_envs=4", "max_steps=205", "export=true", "device=cpu",
        f"report={evals / 'flat.json'}", cwd=work)
    shutil.copy(evals / "flat.json", evals / "mass_2.5.json")  # the sweep's files are read the same way
    shutil.copy(evals / "flat.json", evals / "flat_no_integrator.json")  # ... and the policy-alone row
    moves = {"front_low->rear_high": {"targets": 2, "fallen": 0}, "all": {"targets": 2, "fallen": 0}}
    flat_report = json.loads((evals / "flat.json").read_text())
    (evals / "transitions.json").write_text(json.dumps({**flat_report, "per_move": moves}))
    run("deploy.py", f"policy={run_dir / 'exported' / 'policy.pt'}", "num_targets=1", "hold_s=0.5",
        f"report={evals / 'deploy.json'}", cwd=work)
    out = run("-m", "wbpose.tools.ship", f"exported={run_dir / 'exported'}", f"eval={evals}",
              f"out={tmp_path / 'policies'}", "iterations=2", "gpu_minutes=0", "card=CPU", cwd=work)
    meta = json.loads((tmp_path / "policies" / "pose_tracking_alma.json").read_text())
    report = json.loads((evals / "flat.json").read_text())
    assert report["commands"] == 4  # 4 worlds, one command each completed at step 200
    assert meta["evaluation"]["flat"]["commands"] == 4 and "per_command" not in meta["evaluation"]["flat"]
    assert meta["evaluation"]["flat"]["position_error_window_cm"] == report["position_error_window_cm"]
    assert list(meta["evaluation"]["mass_sweep"]) == ["2.5"]
    assert meta["evaluation"]["transitions"] == moves
    assert meta["evaluation"]["flat"]["integrator"] is None  # the run's command has none
    assert meta["evaluation"]["flat_no_integrator"]["commands"] == 4
    assert "| the same, the policy alone (no command integrator) | 4 |" in out.stdout
    assert meta["training"] == {"iterations": 2, "gpu_minutes": 0.0, "card": "CPU", "recipe": ""}
    assert meta["joint_names"][0] == "LF_HAA" and meta["observation"]["dim"] == 54
    assert (tmp_path / "policies" / "pose_tracking_alma.pt").read_bytes() == (run_dir / "exported" / "policy.pt").read_bytes()
    assert "| flat, EE mass U[0, 2] kg | 4 |" in out.stdout
    deployed = json.loads((evals / "deploy.json").read_text())
    assert meta["evaluation"]["deploy"]["targets"] == 1 and "per_target" not in meta["evaluation"]["deploy"]
    assert meta["evaluation"]["deploy"]["position_error_window_cm"] == deployed["position_error_window_cm"]
    assert "deploy.py, no added mass" in out.stdout

    from wbpose.tools.ship import main as ship
    from wbpose.errors import ConfigError

    shipped = {p.name: p.read_bytes() for p in (tmp_path / "policies").iterdir()}
    broken = tmp_path / "broken"
    broken.mkdir()
    for bad, message in (({**report, "commands": 0}, "no commands evaluated"),
                         ({k: v for k, v in report.items() if k != "position_error_final_cm"},
                          "position_error_final_cm lacks"),
                         ({k: v for k, v in report.items() if k != "per_command"}, "no per_command errors"),
                         (None, "not a play.py suite=transitions report")):
        (broken / "flat.json").write_text(json.dumps(bad or report))
        if bad is None:  # a transitions.json without its per_move
            (broken / "transitions.json").write_text(json.dumps(report))
        with pytest.raises(ConfigError, match=message):
            ship([f"exported={run_dir / 'exported'}", f"eval={broken}", f"out={tmp_path / 'policies'}", "plot=true"])
    stale = tmp_path / "stale_export"  # an export stopped between its two files
    shutil.copytree(run_dir / "exported", stale)
    (stale / "policy.pt").write_bytes((stale / "policy.onnx").read_bytes())
    with pytest.raises(ConfigError, match="describes another policy than"):
        ship([f"exported={stale}", f"eval={evals}", f"out={tmp_path / 'policies'}"])
    assert {p.name: p.read_bytes() for p in (tmp_path / "policies").iterdir()} == shipped  # nothing replaced

    # a ship stopped between its two files: the new .pt beside the old .json is refused by name
    import hashlib

    from wbpose.apps import play
    from wbpose.apps.deploy import main as deploy

    pt = tmp_path / "policies" / "pose_tracking_alma.pt"
    assert meta["policy_sha256"] == hashlib.sha256(pt.read_bytes()).hexdigest()
    pt.write_bytes((run_dir / "exported" / "policy.onnx").read_bytes())
    for main, args in ((play.main, ["device=cpu", "max_steps=1"]), (deploy, ["num_targets=1"])):
        with pytest.raises(ConfigError, match="describes another policy than .*pose_tracking_alma.pt"):
            main([f"policy={pt}", *args])


def test_a_new_export_of_a_shipped_network_keeps_its_evaluation_and_nothing_else(trained, tmp_path):
    """evaluation_from=: the earlier ship's evaluation and training record go with a new export of
    the same checkpoint, the .onnx along; another network or another contract value is refused."""
    import shutil

    from wbpose.errors import ConfigError
    from wbpose.export import quiet_torchscript_deprecation
    from wbpose.io import file_sha256
    from wbpose.tools.ship import main as ship

    work, run_dir = trained
    evals = tmp_path / "eval"
    evals.mkdir()
    run("play.py", f"checkpoint={run_dir}", "num_envs=2", "max_steps=205", "export=true", "device=cpu",
        f"report={evals / 'flat.json'}", cwd=work)
    first, again = tmp_path / "first", tmp_path / "again"
    run("-m", "wbpose.tools.ship", f"exported={run_dir / 'exported'}", f"eval={evals}", f"out={first}",
        "iterations=2", "card=CPU", cwd=work)
    assert (first / "pose_tracking_alma.onnx").read_bytes() == (run_dir / "exported" / "policy.onnx").read_bytes()
    earlier = json.loads((first / "pose_tracking_alma.json").read_text())
    out = run("-m", "wbpose.tools.ship", f"exported={run_dir / 'exported'}",
              f"evaluation_from={first / 'pose_tracking_alma.json'}", f"out={again}", cwd=work)
    meta = json.loads((again / "pose_tracking_alma.json").read_text())
    assert meta["evaluation"] == earlier["evaluation"] and meta["training"] == earlier["training"]
    assert meta["policy_sha256"] == file_sha256(again / "pose_tracking_alma.pt")
    assert "| flat, EE mass U[0, 2] kg | " in out.stdout

    changed = tmp_path / "changed"  # the earlier file said another action scale
    shutil.copytree(first, changed)
    (changed / "pose_tracking_alma.json").write_text(json.dumps({**earlier, "action_scale": [9.0] * 18}))
    other = tmp_path / "other"  # another network, its pair consistent
    shutil.copytree(first, other)
    with quiet_torchscript_deprecation():
        net = torch.jit.load(str(other / "pose_tracking_alma.pt"))
    weight = next(k for k in net.state_dict() if k.startswith("mlp.") and k.endswith("weight"))
    with torch.no_grad():
        net.state_dict()[weight].add_(0.1)
    net.save(str(other / "pose_tracking_alma.pt"))
    (other / "pose_tracking_alma.json").write_text(json.dumps({**earlier, "policy_sha256": file_sha256(
        other / "pose_tracking_alma.pt")}))
    for folder, message in ((changed, r"action_scale\[0\]: the new export states it otherwise"),
                            (other, "computes other actions")):
        with pytest.raises(ConfigError, match=message):
            ship([f"exported={run_dir / 'exported'}", f"evaluation_from={folder / 'pose_tracking_alma.json'}",
                  f"out={tmp_path / 'refused'}"])
    units = tmp_path / "units"  # a word that is a value, not an explanation: the observation's units
    shutil.copytree(first, units)
    layout = [dict(r) for r in earlier["observation"]["layout"]]
    layout[0]["units"] = "cm" if layout[0].get("units") != "cm" else "m"
    (units / "pose_tracking_alma.json").write_text(json.dumps({**earlier, "observation": {**earlier["observation"],
                                                                                         "layout": layout}}))
    with pytest.raises(ConfigError, match=r"observation\.layout\[0\]\.units: the new export states it otherwise"):
        ship([f"exported={run_dir / 'exported'}", f"evaluation_from={units / 'pose_tracking_alma.json'}",
              f"out={tmp_path / 'refused'}"])
    for extra, message in (([f"eval={evals}"], "or evaluation_from="), (["iterations=5"], "leave out iterations=")):
        with pytest.raises(ConfigError, match=message):
            ship([f"exported={run_dir / 'exported'}", f"evaluation_from={first / 'pose_tracking_alma.json'}",
                  f"out={tmp_path / 'refused'}", *extra])
    assert not (tmp_path / "refused").exists()
    bare = tmp_path / "bare_export"  # an export without its .onnx, shipped over a ship that has one
    bare.mkdir()
    for name in ("policy.pt", "policy.json"):
        shutil.copy(run_dir / "exported" / name, bare / name)
    with pytest.raises(ConfigError, match="has no policy.onnx, and .*pose_tracking_alma.onnx is an earlier network's"):
        ship([f"exported={bare}", f"evaluation_from={first / 'pose_tracking_alma.json'}", f"out={again}"])


@pytest.mark.slow
def test_a_run_starts_from_the_shipped_policy_and_warms_its_critic_first(tmp_path):
    """init_policy=: the actor (weights and normaliser) of the TorchScript file, the critic alone
    trained for critic_warmup iterations, then both; the provenance written into params/."""
    shipped = ROOT / "policies" / "pose_tracking_alma.pt"
    run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=3", "device=cpu", "log_root=logs",
        f"init_policy={shipped}", "critic_warmup=2", "agent.save_interval=1", "agent.actor.init_std=0.2", cwd=tmp_path)
    (run_dir,) = (tmp_path / "logs" / "pose_tracking_flat").iterdir()
    from wbpose.export import quiet_torchscript_deprecation

    with quiet_torchscript_deprecation():
        jit = torch.jit.load(str(shipped)).state_dict()
    mlp = [k for k in jit if k.startswith("mlp.")]
    ckpts = [torch.load(run_dir / f"model_{i}.pt", weights_only=False) for i in range(3)]
    for ck in ckpts[:2]:  # frozen: the shipped weights exactly, the std as configured
        for k in mlp:
            torch.testing.assert_close(ck["actor_state_dict"][k], jit[k], rtol=0, atol=0)
        assert torch.allclose(ck["actor_state_dict"]["distribution.std_param"], torch.tensor(0.2))
    # the normaliser came from the file (its count of millions of samples barely moves)
    torch.testing.assert_close(ckpts[0]["actor_state_dict"]["obs_normalizer._mean"], jit["obs_normalizer._mean"],
                               atol=1e-4, rtol=0)
    assert not torch.equal(ckpts[0]["critic_state_dict"]["mlp.0.weight"], ckpts[1]["critic_state_dict"]["mlp.0.weight"])
    assert any(not torch.equal(ckpts[2]["actor_state_dict"][k], jit[k]) for k in mlp)  # then the actor learns
    init = (run_dir / "params" / "init.yaml").read_text()
    assert str(shipped) in init and "critic_warmup: 2" in init and "action_std_from: agent.actor.init_std" in init


@pytest.mark.parametrize(("args", "message"), [
    (["init_policy=nowhere/policy.pt"], "init_policy not found"),
    (["init_policy={shipped}", "resume=true"], "does not go with resume"),
    (["critic_warmup=5"], "goes with init_policy"),
    (["init_policy={shipped}", "critic_warmup=-1"], "critic_warmup must be >= 0"),
    (["init_policy={bad}"], "not a TorchScript policy"),
    (["init_policy={shipped}", "agent.actor.hidden_dims=[64]"], "does not fit this task's actor"),
    (["init_policy={other}"], "its observation terms (from policy.json) are not this task's"),
    (["init_policy={odd_std}"], "action_std must be 18 positive numbers"),
    (["init_policy={stale}"], "describes another policy than"),
])
def test_init_policy_refuses_bad_input_with_exit_2(tmp_path, args, message):
    bad = tmp_path / "policy.pt"
    bad.write_text("not a model")
    shipped = ROOT / "policies" / "pose_tracking_alma.pt"
    meta = json.loads(shipped.with_suffix(".json").read_text())
    for name, change in (("other", lambda m: m["observation"]["layout"].reverse()),
                         ("odd_std", lambda m: m.update(action_std=0.3)),
                         ("stale", lambda m: m.update(policy_sha256="0" * 64))):
        (tmp_path / name).mkdir()
        (tmp_path / name / "policy.pt").write_bytes(shipped.read_bytes())
        changed = json.loads(json.dumps(meta))
        change(changed)
        (tmp_path / name / "policy.json").write_text(json.dumps(changed))
    args = [a.format(shipped=shipped, bad=bad, other=tmp_path / "other" / "policy.pt",
                     odd_std=tmp_path / "odd_std" / "policy.pt", stale=tmp_path / "stale" / "policy.pt")
            for a in args]
    out = run("train.py", "task=pose_tracking_flat", "num_envs=2", "max_iterations=1", "device=cpu", "log_root=logs",
              *args, cwd=tmp_path, check=False)
    assert out.returncode == 2 and message in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "logs").exists()  # a refused start writes no run


def test_an_export_carries_its_action_std_and_a_run_from_it_takes_it(exported_run, tmp_path):
    work, run_dir = exported_run
    meta = json.loads((run_dir / "exported" / "policy.json").read_text())
    ckpt = torch.load(work / meta["checkpoint"], weights_only=False)
    std = ckpt["actor_state_dict"]["distribution.std_param"]
    assert meta["action_std"] == pytest.approx(std.tolist(), rel=1e-6) and len(meta["action_std"]) == 18
    assert not torch.allclose(std, torch.full_like(std, std[0].item()))  # trained apart, not the init value
    run("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=1", "device=cpu", "log_root=logs",
        f"init_policy={run_dir / 'exported' / 'policy.pt'}", "critic_warmup=1", cwd=tmp_path)
    (new_run,) = (tmp_path / "logs" / "pose_tracking_flat").iterdir()
    started = torch.load(new_run / "model_0.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"]
    torch.testing.assert_close(started, std)  # frozen through its one iteration: the file's std exactly


def test_the_transition_suite_plays_each_move_from_a_standing_reset(trained, tmp_path):
    """suite=transitions: one world per episode of two fixed targets, the first in its move's
    start region and the second in its end region; per_move reports each move's second targets."""
    from wbpose.targets import TRANSITION_REGIONS, TRANSITIONS

    work, run_dir = trained
    report = tmp_path / "suite.json"
    out = run("play.py", f"checkpoint={run_dir / 'model_1.pt'}", "device=cpu", "suite=transitions", "suite_moves=1",
              "env.commands.ee_pose.params.resampling_time_s=1.0", "env.commands.ee_pose.params.reward_window_s=0.5",
              f"report={report}", cwd=work)
    data = json.loads(report.read_text())
    assert data["num_envs"] == len(TRANSITIONS) and data["targets_from"] == "suite transitions, 1 per move"
    per, fell = data["per_command"], data["per_failure"]
    for world, place, label, target in zip(per["world"], per["place"], per["label"], per["target_heading_m"]):
        start, end = TRANSITIONS[world]
        assert place in (1, 2)  # a world stops after its second command
        assert label == ("start" if place == 1 else f"{start}->{end}")
        assert TRANSITION_REGIONS[start if place == 1 else end](target)
    assert 0.0 <= min(per["arm_body_contact_share"]) <= max(per["arm_body_contact_share"]) <= 1.0
    moves = data["per_move"]
    assert list(moves)[-1] == "all" and set(moves) - {"all"} <= {f"{a}->{b}" for a, b in TRANSITIONS}
    # every world played its second command, unless it fell in its first
    assert moves["all"]["targets"] + sum(p == 1 for p in fell["place"]) == len(TRANSITIONS)
    assert "transition (its second target)" in out.stdout


def test_the_viewer_without_a_display_is_refused_before_the_env_is_built(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = run("play.py", "viewer=true", "device=cpu", cwd=tmp_path, env=env, check=False)
    assert out.returncode == 2 and "viewer=true needs a display" in out.stderr
    assert not (tmp_path / "logs").exists()
