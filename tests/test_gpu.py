"""GPU-only paths: the whole env step captured as one CUDA graph (skipped on CPU)."""

import pytest
import torch
import warp as wp

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA graphs need a GPU (run on the device machine)")


def make_env(graph: bool, n: int = 64, curriculum: dict | None = None, command: dict | None = None,
             weights: dict | None = None):
    """pose_tracking_flat on the GPU without random physics; ``curriculum`` adds terms, ``command``
    sets the ee_pose command's params, ``weights`` reward weights."""
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs = n
    cfg.device = "cuda"
    cfg.sim.graph_env_step = graph
    for name in ("ee_mass", "ee_impulse", "push_base"):  # random physics would part the two envs
        cfg.events[name] = None
    cfg.curriculum.update(curriculum or {})
    cfg.commands["ee_pose"].params.update(command or {})
    for name, weight in (weights or {}).items():
        cfg.rewards[name].weight = weight
    env = ManagerBasedRLEnv(cfg)
    env.set_training(False)
    return env


def test_a_graph_captured_env_step_behaves_like_the_eager_one():
    graphed, eager = make_env(True), make_env(False)
    cmd_g, cmd_e = graphed.command("ee_pose"), eager.command("ee_pose")
    zero = torch.zeros(64, 18, device="cuda")
    targets = []
    dones_g = dones_e = None
    for step in range(1, 605):
        _, rew_g, dones_g, ex_g = graphed.step(zero)
        _, rew_e, dones_e, ex_e = eager.step(zero)
        targets.append(cmd_g.target_pos_w[0].clone())
        if step == 600:
            assert bool(ex_g["time_outs"].all()) and bool(ex_e["time_outs"].all())
    assert graphed._graph is not None and eager._graph is None
    torch.testing.assert_close(graphed.episode_length_buf, eager.episode_length_buf)
    torch.testing.assert_close(cmd_g.time_in_command, cmd_e.time_in_command)
    # the same physics: zero actions, the same resets (targets differ: other random draws)
    torch.testing.assert_close(graphed.sim.qpos, eager.sim.qpos, atol=2e-3, rtol=0)
    # the target changes exactly when a command is due (steps 200, 400, and the reset at 600)
    changes = [i + 1 for i in range(1, len(targets)) if not torch.equal(targets[i], targets[i - 1])]
    assert changes == [200, 400, 600]
    # outputs handed out are copies: the next replay does not change them
    obs, *_ = graphed.step(zero)
    kept = obs["policy"].clone()
    graphed.step(zero)
    assert torch.equal(obs["policy"], kept)


def test_graph_env_logs_and_rewards_are_finite():
    env = make_env(True, n=256)
    for _ in range(50):
        _, rew, _, extras = env.step(2 * torch.rand(256, 18, device="cuda") - 1)
        assert torch.isfinite(rew).all()
    assert extras["log"] == {} or all(torch.isfinite(v).all() for v in extras["log"].values())


def test_noise_follows_set_training_after_the_step_was_captured():
    env = make_env(True)
    zero = torch.zeros(64, 18, device="cuda")
    for _ in range(5):
        env.step(zero)
    assert env._graph is not None
    env.set_training(True)
    obs, *_ = env.step(zero)
    assert not torch.equal(obs["policy"], obs["critic"][:, :54])  # noisy actor, clean critic
    env.set_training(False)
    obs, *_ = env.step(zero)
    assert torch.equal(obs["policy"], obs["critic"][:, :54])


def test_the_rough_mix_with_randomisation_runs_as_a_graph():
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking").env_cfg()
    cfg.scene.num_envs = 128
    cfg.device = "cuda"
    cfg.scene.terrain.num_rows, cfg.scene.terrain.num_cols = 3, 6
    cfg.events["reset_robot"].params["per_cell"] = 4
    env = ManagerBasedRLEnv(cfg)
    for _ in range(300):
        _, rew, _, _ = env.step(2 * torch.rand(128, 18, device="cuda") - 1)
        assert torch.isfinite(rew).all()
    assert env._graph is not None and int(env.unstable_count) == 0


def test_a_reward_weight_ramp_advances_inside_the_graph():
    """The ramp's step count and the weight it writes live on the device: replays of the captured
    step move the weight along the same line as eager calls do (tests/test_managers.py)."""
    from wbpose.managers import CurriculumTermCfg, RewardWeightRamp

    env = make_env(True, curriculum={"ramp": CurriculumTermCfg(RewardWeightRamp, params={
        "reward": "joint_acc", "start": 0.2, "begin_steps": 4, "end_steps": 12})})
    scale = env.reward_manager.scale("joint_acc")
    zero = torch.zeros(64, 18, device="cuda")
    seen = []
    for _ in range(16):
        env.step(zero)
        seen.append(scale.item())
    assert env._graph is not None
    steps = torch.arange(1, 17, dtype=torch.float64)
    expected = 0.2 + 0.8 * ((steps - 4) / 8).clamp(0, 1)
    assert seen[-1] != 0.0
    torch.testing.assert_close(torch.tensor(seen, dtype=torch.float64) / seen[-1], expected, rtol=1e-5, atol=1e-6)


def test_the_arm_body_contact_cost_inside_the_graph_is_the_eager_reading():
    """With its weight on, the term runs in the captured step: each step's value is what reading
    the contacts after the step gives, and the worlds whose forearm is folded into the trunk pay."""
    env = make_env(True, n=8, weights={"arm_body_contact": -5.0})
    action = torch.zeros(8, 18, device="cuda")
    action[::2, 13], action[::2, 14] = 4.6, 3.2  # SH_FLE and EL_FLE targets 1.6 and 3.0 rad
    paid = torch.zeros(8, device="cuda")
    for _ in range(60):
        _, _, dones, _ = env.step(action)
        value = env.reward_manager.step_values["arm_body_contact"]
        expect = -5.0 * env.step_dt * env.sim.arm_body_contact().float()
        kept = ~dones.bool()  # a reset world's contacts are the next step's to read
        torch.testing.assert_close(value[kept], expect[kept])
        paid += value < 0
    assert env._graph is not None
    assert bool((paid[::2] > 20).all()) and not bool(paid[1::2].any())


def test_reward_peaks_are_taken_inside_the_graph_and_restart_at_each_log():
    """Reward_peak/<term> is a device buffer the captured step maximises into; the log after a
    replay reads and restarts it (tests/test_managers.py checks the eager semantics)."""
    env = make_env(True)
    every = env.cfg.log_interval
    scale = abs(env.reward_manager.scale("action_rate").item())
    hold = torch.zeros(64, 18, device="cuda")
    logs = []
    for step in range(2 * every + 1):
        # constant actions while eager, then +-0.1 on every joint, alternating, for replays only
        flip = 0.1 * (1 if step % 2 else -1) if 5 <= step < every else None
        action = hold if flip is None else torch.full((64, 18), flip, device="cuda")
        if flip is not None:
            hold = action
        _, _, _, extras = env.step(action)
        if "Reward_peak/action_rate" in extras["log"]:
            logs.append(extras["log"]["Reward_peak/action_rate"].item())
    assert env._graph is not None and len(logs) == 3  # at steps 0, every and 2 every
    assert logs[1] == pytest.approx(18 * 0.2 ** 2 * scale, rel=1e-4)  # a full swing of 0.2, in a replay
    assert logs[2] == 0.0  # held still since: restarted by the previous log


def test_arm_starts_follow_set_training_inside_the_graph():
    from conftest import arm_start_env, check_arm_starts_follow_set_training

    env = arm_start_env("cuda", graph=True)
    check_arm_starts_follow_set_training(env)
    assert env._graph is not None


def test_hard_command_replay_runs_inside_the_graph_and_follows_set_training():
    # a command every 10 steps, every one of them "far off"
    env = make_env(True, command={"resampling_time_s": 0.2, "reward_window_s": 0.1, "replay_probability": 0.5,
                                  "replay_min_error": 1e-6, "replay_buffer_size": 256})
    cmd = env.command("ee_pose")
    env.set_training(True)
    for _ in range(60):
        env.step(torch.zeros(64, 18, device="cuda"))
    assert env._graph is not None
    stored, replayed = int(cmd.replay_pushed), int(cmd.replayed)
    assert stored >= 64 * 5 and replayed > 0  # 5 completions per world; about half of the later draws replayed
    env.set_training(False)
    for _ in range(30):
        env.step(torch.zeros(64, 18, device="cuda"))
    assert int(cmd.replay_pushed) == stored and int(cmd.replayed) == replayed


def test_a_training_rollout_step_reads_nothing_from_the_gpu():
    """The runner's rollout, step by step as rsl_rl's loop runs it (action, env step, the NaN
    check, the storage, the logger's bookkeeping), under torch's sync debug mode: any host read
    inside it raises. The reads come once per iteration, at the update and the log."""
    from wbpose import tasks
    from wbpose.envs.rsl_rl import RslRlVecEnv
    from wbpose.rl import FiniteCheck, Runner, rollout_step

    env = make_env(True, n=256)
    env.set_training(True)
    vec = RslRlVecEnv(env)
    agent = tasks.get("pose_tracking_flat").agent_cfg()
    runner = Runner(vec, agent.to_rsl_rl(), log_dir=None, device="cuda")
    runner.logger.writer = object()  # the logger's bookkeeping on, as in training
    alg, finite = runner.alg, FiniteCheck()
    obs = vec.get_observations().to("cuda")
    alg.train_mode()

    with torch.inference_mode():
        for _ in range(3):  # the first step captures the env's graph
            obs = rollout_step(runner, obs, finite)
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")
        try:
            for _ in range(5):
                obs = rollout_step(runner, obs, finite)
        finally:
            torch.cuda.set_sync_debug_mode("default")
    finite.raise_if_not_finite()
    runner.logger.flush()
