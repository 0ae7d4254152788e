"""The locomotion task: its configs, its terms on known states, the terrain curriculum's rule,
training and play end to end, and the initial-state collector the pose task loads from."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import run_script

from wbpose import tasks
from wbpose.config import flatten, to_dict

# a two-cell grid: the collector's and the pose task's envs agree on it (the same terrain key)
TINY = ["env.scene.terrain.num_rows=1", "env.scene.terrain.num_cols=2", "env.scene.terrain.cell_size=4.0",
        "env.scene.terrain.proportions={flat: 0.5, rough: 0.5}"]


@pytest.fixture(scope="module")
def loco_env():
    """A 4-world locomotion_flat env on the CPU, shared by this module."""
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("locomotion_flat").env_cfg()
    cfg.scene.num_envs = 4
    cfg.device = "cpu"
    return ManagerBasedRLEnv(cfg)


def test_both_variants_are_registered_and_the_flat_one_overrides_ground_reset_curriculum_and_weights():
    rough = flatten(to_dict(tasks.get("locomotion").env_cfg()))
    flat = flatten(to_dict(tasks.get("locomotion_flat").env_cfg()))
    changed = {".".join(k.split(".")[:2]) for k in set(rough) ^ set(flat)}
    changed |= {".".join(k.split(".")[:2]) for k in set(rough) & set(flat) if rough[k] != flat[k]}
    # the flat variant has no curriculum term left: its empty dict flattens to the key "curriculum"
    assert changed == {"scene.terrain", "events.reset_robot", "curriculum", "curriculum.terrain_levels",
                       "rewards.flat_orientation", "rewards.joint_torque", "rewards.feet_air_time"}
    assert flat["rewards.flat_orientation.weight"] == -5.0 and rough["rewards.flat_orientation.weight"] == 0.0
    cfg = tasks.get("locomotion").env_cfg()
    from wbpose.robots import get

    assert tuple(cfg.actions["joint_pos"].joint_names) == tuple(get("alma").leg_joint_names)
    agent = tasks.get("locomotion").agent_cfg()
    assert tuple(agent.actor.hidden_dims) == (512, 256, 128) and agent.num_steps_per_env == 24
    assert agent.max_iterations >= 1500


def test_the_legs_are_the_actions_and_the_arm_holds_q_def_under_random_leg_actions(loco_env):
    env = loco_env
    env.reset()
    names = env.robot.joint_names
    legs = [names.index(j) for j in env.robot.leg_joint_names]
    arm = [names.index(j) for j in env.robot.arm_joint_names]
    q_def = torch.tensor(env.robot.default_joint_pos)
    assert env.num_actions == 12 and env.action_manager.joint_names == tuple(env.robot.leg_joint_names)
    # 3 base velocities, gravity, command, 18 joint angles, 18 joint velocities, 12 actions
    assert env.obs_buf["policy"].shape == (4, 3 + 3 + 3 + 3 + 18 + 18 + 12)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        a = torch.randn(4, 12, generator=gen)
        env.step(a)
        torch.testing.assert_close(env.sim.ctrl[:, arm], q_def[arm].expand(4, -1))
        torch.testing.assert_close(env.sim.ctrl[:, legs], 0.5 * a + q_def[legs])
    # the arm is observed: its joints' columns of joint_pos_rel are part of the observation
    env.set_training(False)  # no observation noise
    obs = env.observation_manager.compute_group("policy")
    torch.testing.assert_close(obs[:, 12:30], env.state.joint_pos - q_def)


def test_velocity_tracking_rewards_peak_at_zero_error(loco_env):
    from wbpose.tasks.locomotion import mdp

    env = loco_env
    cmd = env.command("base_velocity")
    s = env.state
    measured = torch.cat((s.base_lin_vel_b[:, :2], s.base_ang_vel_b[:, 2:3]), -1)
    try:
        cmd.command.copy_(measured)
        torch.testing.assert_close(mdp.track_lin_vel_xy_exp(env), torch.ones(4))
        torch.testing.assert_close(mdp.track_ang_vel_z_exp(env), torch.ones(4))
        cmd.command.copy_(measured + torch.tensor([0.3, 0.4, 0.5]))  # |d_xy| = 0.5, d_yaw = 0.5
        torch.testing.assert_close(mdp.track_lin_vel_xy_exp(env, std=0.5), torch.full((4,), math.exp(-1.0)))
        torch.testing.assert_close(mdp.track_ang_vel_z_exp(env, std=0.5), torch.full((4,), math.exp(-1.0)))
    finally:
        env.reset()


def test_the_command_draws_within_its_ranges_and_follows_heading_and_stop_commands(loco_env):
    env = loco_env
    cmd = env.command("base_velocity")
    all_worlds = torch.ones(4, dtype=torch.bool)
    seen = []
    for _ in range(50):
        cmd.resample(all_worlds)
        seen.append(cmd.command.clone())
        # standing commands are zero; heading ones are k x heading error, clipped to the yaw range
        assert (cmd.command[cmd.is_standing] == 0).all()
    seen = torch.cat(seen)
    assert seen.abs().max() <= 1.0 + 1e-6 and seen[:, 0].min() < -0.5 and seen[:, 0].max() > 0.5
    cmd.set_command(torch.tensor([0.3, 0.0, 0.0]))
    cmd.resample(all_worlds)  # a fixed command holds through resamples
    torch.testing.assert_close(cmd.command, torch.tensor([0.3, 0.0, 0.0]).expand(4, 3))
    cmd.release()
    env.reset()
    assert not torch.allclose(cmd.command, torch.tensor([0.3, 0.0, 0.0]).expand(4, 3))


def _air_time_env(moving=True):
    """A stand-in env for FeetAirTime: four feet, their forces set by the test."""
    state = SimpleNamespace(foot_forces_w=torch.zeros(1, 4, 3))
    command = SimpleNamespace(command=torch.tensor([[0.5 if moving else 0.0, 0.0, 0.0]]))
    env = SimpleNamespace(num_envs=1, device="cpu", step_dt=0.02, state=state,
                          robot=SimpleNamespace(foot_geoms=("a", "b", "c", "d")), command=lambda name: command)
    return env


@pytest.mark.parametrize("air_steps, moving, expect", [(24, True, 0.0), (34, True, 0.2), (9, True, -0.3),
                                                       (34, False, 0.0)])
def test_feet_air_time_pays_a_swing_longer_than_the_threshold_at_its_touchdown(air_steps, moving, expect):
    from wbpose.tasks.locomotion.mdp import FeetAirTime

    env = _air_time_env(moving)
    term = FeetAirTime(env, threshold=0.5)
    down = torch.tensor([[0.0, 0.0, 100.0]])
    env.state.foot_forces_w[:] = down
    total = []
    for step in range(air_steps + 3):
        # foot 0 leaves the ground for air_steps steps, the others stand throughout
        env.state.foot_forces_w[0, 0] = 0.0 if 1 <= step <= air_steps else down
        total.append(float(term(env)[0]))
    touchdown = air_steps + 1  # the flight includes the touchdown step (legged_gym's count)
    assert total[touchdown] == pytest.approx(expect, abs=1e-6)
    assert all(v == 0.0 for i, v in enumerate(total) if i != touchdown)


def _curriculum_env(levels, pos_xy, command_xy, rows=4, cell=8.0):
    n = len(levels)
    origins = torch.zeros(rows, 1, 3)
    env = SimpleNamespace(
        num_envs=n, terrain=SimpleNamespace(cfg=SimpleNamespace(cell_size=cell)), terrain_origins=origins,
        terrain_levels=torch.tensor(levels), terrain_types=torch.zeros(n, dtype=torch.long),
        max_episode_length=1000, step_dt=0.02, curriculum_mask=torch.ones(n, dtype=torch.bool),
        state=SimpleNamespace(base_pos_w=torch.cat((torch.tensor(pos_xy), torch.zeros(n, 1)), -1)))
    env.env_origins = origins[env.terrain_levels, env.terrain_types]
    command = SimpleNamespace(command=torch.cat((torch.tensor(command_xy), torch.zeros(n, 1)), -1))
    env.command = lambda name: command
    return env


def test_the_terrain_curriculum_moves_up_after_half_a_cell_and_down_below_half_the_commanded_distance():
    from wbpose.tasks.locomotion.mdp import TerrainLevelsVel

    # 20 s episodes, 8 m cells: up beyond 4 m walked; down below 0.5 x |v*| x 20 s
    pos = [[4.5, 0.0], [3.0, 0.0], [3.0, 0.0], [0.0, 1.0], [4.1, 0.0], [0.5, 0.0]]
    command = [[0.1, 0.0], [0.2, 0.0], [0.4, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]
    env = _curriculum_env([1, 1, 1, 0, 3, 2], pos, command)
    term = TerrainLevelsVel(env, max_init_level=5)
    env.terrain_levels.copy_(torch.tensor([1, 1, 1, 0, 3, 2]))  # past the random start levels
    env.curriculum_mask = torch.tensor([True, True, True, True, True, False])
    term(env)
    levels = env.terrain_levels.tolist()
    assert levels[:4] == [2, 1, 0, 0]  # up; 3 m >= 2 m asked: stays; 3 m < 4 m asked: down; floor at 0
    assert 0 <= levels[4] < 4  # past the top level (3): a random level
    assert levels[5] == 2  # not being reset: unchanged
    assert term.state_dict()["levels"].tolist() == levels


def test_the_collector_keeps_upright_robots_on_the_grid_and_drops_fallen_tilted_and_off_grid_ones():
    from wbpose.tasks.locomotion.collect_states import select_states
    from wbpose.terrains import TerrainCfg, TerrainGenerator
    from wbpose.utils.math import quat_from_euler_xyz

    terrain = TerrainGenerator(TerrainCfg(num_rows=1, num_cols=2, cell_size=4.0, border=1.0,
                                          proportions={"flat": 1.0}))
    origins = torch.as_tensor(terrain.cell_origins, dtype=torch.float32).reshape(-1, 3)
    roll = torch.tensor([0.0, 54.0, 56.0, 0.0, 0.0, 10.0]) * math.pi / 180
    quat = quat_from_euler_xyz(roll, torch.zeros(6), torch.zeros(6))
    xy = torch.stack([origins[0, :2], origins[0, :2], origins[1, :2], origins[1, :2], torch.tensor([50.0, 0.0]),
                      origins[1, :2] + torch.tensor([0.0, -1.5])])
    qpos = torch.cat((xy, torch.full((6, 1), 0.6), quat, torch.zeros(6, 18)), -1)
    qvel = torch.arange(6 * 24, dtype=torch.float32).view(6, 24)
    fell = torch.tensor([False, False, False, True, False, False])
    data, counts = select_states(terrain, qpos, qvel, fell, 55.0)
    assert counts == {"robots": 6, "kept": 3, "fallen": 1, "tilted": 1, "off_grid": 1}
    assert data["valid"].sum(-1).tolist() == [[2, 1]]  # robot 5 walked 1.5 m but is still on cell 1
    assert data["qpos"].shape == (1, 2, 2, 25) and data["qvel"].shape == (1, 2, 2, 24)
    np.testing.assert_allclose(data["qvel"][0, 1, 0], qvel[5].numpy())


def test_the_collector_refuses_a_missing_policy_in_one_line(tmp_path):
    out = run_script("-m", "wbpose.tasks.locomotion.collect_states", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "policy=<policy.pt> is required" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = run_script("-m", "wbpose.tasks.locomotion.collect_states", "policy=nope.pt", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "Traceback" not in out.stderr


@pytest.mark.slow
def test_the_collector_writes_walked_states_that_the_pose_task_loads(tmp_path, monkeypatch, capsys):
    """A randomly initialised policy of the right shape walks the tiny grid: the file is written
    in the cache, loads, names the policy and terrain; a second run finds it; the pose task's
    reset takes it and says so."""
    import os

    from wbpose.envs import ManagerBasedRLEnv
    from wbpose.envs import initial_states as ist
    from wbpose.export import quiet_torchscript_deprecation
    from wbpose.io import file_sha256

    cache = tmp_path / "cache"
    env = {**os.environ, "WBPOSE_CACHE": str(cache)}
    torch.manual_seed(0)
    actor = torch.nn.Linear(60, 12)
    torch.nn.init.normal_(actor.weight, std=0.01)
    torch.nn.init.zeros_(actor.bias)
    with quiet_torchscript_deprecation():
        torch.jit.script(actor).save(str(tmp_path / "policy.pt"))
    args = ["wbpose.tasks.locomotion.collect_states", f"policy={tmp_path / 'policy.pt'}", "per_cell=2",
            "walk_s=0.3", "stop_s=0.1", "device=cpu", "env.events.reset_robot.params.per_cell=1", *TINY]
    out = run_script("-m", *args, cwd=tmp_path, env=env)
    assert "written to" in out.stdout, out.stdout
    files = list((cache / "initial_states").glob("alma_walked_*.npz"))
    assert len(files) == 1
    data, meta = ist.load(files[0])
    assert meta["policy_sha256"] == file_sha256(tmp_path / "policy.pt") and meta["source"] == "walked"
    assert data["qpos"].shape[:2] == (1, 2) and data["qvel"].shape[:3] == data["valid"].shape
    assert meta["counts"]["robots"] == 4 and data["valid"].sum() == meta["counts"]["kept"] > 0
    assert (ist.tilt_deg(torch.as_tensor(data["qpos"][data["valid"]][:, 3:7])) < 55.0).all()
    again = run_script("-m", *args, cwd=tmp_path, env=env)
    assert "already in" in again.stdout

    monkeypatch.setenv("WBPOSE_CACHE", str(cache))
    cfg = tasks.get("pose_tracking").env_cfg()
    cfg.scene.num_envs, cfg.device = 2, "cpu"
    cfg.scene.terrain.num_rows, cfg.scene.terrain.num_cols, cfg.scene.terrain.cell_size = 1, 2, 4.0
    cfg.scene.terrain.proportions = {"flat": 0.5, "rough": 0.5}
    capsys.readouterr()
    pose = ManagerBasedRLEnv(cfg)
    printed = capsys.readouterr().out
    assert sum("walked by locomotion policy" in line for line in printed.splitlines()) == 1, printed
    states = pose.event_manager.terms["reset_robot"].instance.states
    assert states.qvel is not None and int(states.count.sum()) == int(data["valid"].sum())


@pytest.mark.slow
def test_train_then_play_reports_velocity_errors(tmp_path):
    run_script("train.py", "task=locomotion_flat", "device=cpu", "num_envs=16", "max_iterations=2", "log_root=logs",
               cwd=tmp_path)
    runs = list((tmp_path / "logs" / "locomotion_flat").iterdir())
    assert len(runs) == 1
    out = run_script("play.py", f"checkpoint={runs[0]}", "num_envs=4", "max_steps=70", "device=cpu", "export=true",
                     cwd=tmp_path)
    for key in ("velocity_error_x_mps", "velocity_error_y_mps", "velocity_error_yaw_radps"):
        assert key in out.stdout, out.stdout
    report = json.loads((runs[0] / "play_report.json").read_text())
    assert report["task"] == "locomotion_flat" and report["steps"] == 70
    for key in ("velocity_error_x_mps", "velocity_error_y_mps", "velocity_error_yaw_radps"):
        assert set(report[key]) == {"mean", "median", "p90"}
    assert report["steps_tracked"] > 0 and "flat" in report["per_terrain"]
    assert report["failures"] == len(report["per_failure"]["world"])
    meta = json.loads((runs[0] / "exported" / "policy.json").read_text())  # the export path works for the task
    assert meta["task"] == "locomotion_flat" and meta["num_actions"] == 12 and meta["observation"]["dim"] == 60
    assert meta["command"]["lin_vel_x"] == [-1.0, 1.0] and len(meta["joint_names"]) == 12


def test_the_walked_states_hint_names_a_key_the_pose_task_takes():
    """The reset's one line names ``env.events.<reset term>.params.walked=false``: for the pose
    task that key is a declared parameter, so the command line the line suggests is accepted,
    and the settled states stay the default's fallback only while it is true."""
    from wbpose.apps.common import build_configs
    from wbpose.cli import parse_overrides

    task = tasks.get("pose_tracking")
    assert task.env_cfg().events["reset_robot"].params["walked"] is True
    env_cfg = build_configs(task, parse_overrides(["env.events.reset_robot.params.walked=false"]), {})[0]
    assert env_cfg.events["reset_robot"].params["walked"] is False
