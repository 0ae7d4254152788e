"""The pose command's representations (the paper's study): one config key switches the observed
command and the rewards; each observation is continuous where its representation is, and each
tracking reward is largest at the target."""

import math

import pytest
import torch

from wbpose.tasks.pose_tracking.mdp.commands import REPRESENTATIONS, rotation_difference
from wbpose.utils.math import quat_from_euler_xyz, quat_mul

def _env(representation: str, num_envs: int = 2):
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs, cfg.device = num_envs, "cpu"
    cfg.commands["ee_pose"].params["representation"] = representation
    return ManagerBasedRLEnv(cfg)


@pytest.fixture(scope="module")
def rot6d_env():
    return _env("rot6d")


def test_one_key_swaps_the_terms_in_place_and_twice_changes_nothing():
    from wbpose import tasks
    from wbpose.envs.env_cfg import adapt_to_commands

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    keypoint_layout = list(cfg.observations["policy"].terms)
    assert "tracking_std" in cfg.curriculum
    adapt_to_commands(cfg)  # keypoints: nothing to do
    assert list(cfg.observations["policy"].terms) == keypoint_layout
    cfg.commands["ee_pose"].params["representation"] = "euler"
    adapt_to_commands(cfg)
    layout = list(cfg.observations["policy"].terms)
    assert layout == [("pose_error" if k == "keypoint_error" else k) for k in keypoint_layout]
    critic = list(cfg.observations["critic"].terms)
    assert "pose_best_error" in critic and "keypoint_best_dist" not in critic
    rewards = cfg.rewards
    assert "keypoint_tracking" not in rewards and rewards["pose_tracking"].params["std"] == 0.15
    assert rewards["pose_tracking"].weight == 13.0 and rewards["pose_progress"].weight == 80.0
    assert "tracking_std" not in cfg.curriculum  # the paper's kernel is fixed
    before = (list(cfg.observations["policy"].terms), list(cfg.rewards), list(cfg.curriculum))
    adapt_to_commands(cfg)
    assert (list(cfg.observations["policy"].terms), list(cfg.rewards), list(cfg.curriculum)) == before


@pytest.mark.parametrize("representation", ["quaternion", "euler"])
def test_the_observation_has_the_representations_width(representation):
    env = _env(representation)
    obs = env.get_observations()
    assert obs["policy"].shape[-1] == 54 - 9 + REPRESENTATIONS[representation]
    layout = {row["name"]: row for row in env.observation_manager.layout("policy")}
    lo, hi = layout["pose_error"]["slice"]
    torch.testing.assert_close(obs["policy"][:, lo:hi], env.command("ee_pose").command_b)


def _rotations(n=64, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.nn.functional.normalize(torch.randn(n, 4, generator=gen), dim=-1)


def test_the_double_cover_changes_no_representation():
    """q and -q are one rotation: every observed difference is the same for either sign."""
    q_cmd, q_ee = _rotations(seed=1), _rotations(seed=2)
    for rep in ("quaternion", "euler", "rot6d"):
        base = rotation_difference(rep, q_cmd, q_ee)
        for a, b in ((-q_cmd, q_ee), (q_cmd, -q_ee), (-q_cmd, -q_ee)):
            torch.testing.assert_close(rotation_difference(rep, a, b), base, atol=1e-5, rtol=0)


def test_6d_is_continuous_through_the_euler_singularity_and_euler_is_not():
    """A rotation through pitch = 90 deg (Euler's gimbal lock) in small steps: the 6D difference
    moves by about the step each time, the Euler one jumps by about pi."""
    yaw = torch.full((201,), 0.7)
    roll = torch.full((201,), 0.3)
    pitch = torch.linspace(math.pi / 2 - 0.02, math.pi / 2 + 0.02, 201)
    # past 90 deg of pitch the same rotations read as (roll + pi, pi - pitch, yaw + pi)
    q = quat_from_euler_xyz(roll, pitch, yaw)
    ref = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(201, 4)
    steps = {rep: rotation_difference(rep, q, ref).diff(dim=0).norm(dim=-1).max().item() for rep in ("rot6d", "euler")}
    assert steps["rot6d"] < 0.01
    assert steps["euler"] > 3.0


def test_every_difference_is_zero_at_the_target_and_grows_with_the_angle():
    q = _rotations(seed=3)
    for rep in ("quaternion", "euler", "rot6d"):
        at = rotation_difference(rep, q, q)
        expected = torch.zeros_like(at)
        if rep == "quaternion":
            expected[:, 0] = 1.0  # the identity
        torch.testing.assert_close(at, expected, atol=1e-5, rtol=0)
    small = quat_from_euler_xyz(torch.full((64,), 0.05), torch.zeros(64), torch.zeros(64))
    large = quat_from_euler_xyz(torch.full((64,), 0.5), torch.zeros(64), torch.zeros(64))
    size = {"rot6d": lambda d: d.norm(dim=-1), "quaternion": lambda d: d[:, 1:].norm(dim=-1),
            "euler": lambda d: d.norm(dim=-1)}
    for rep in ("quaternion", "rot6d", "euler"):
        # Euler angles wrap at +-pi: their difference grows with the angle only away from the wrap
        ref = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(64, 4) if rep == "euler" else q
        near = size[rep](rotation_difference(rep, quat_mul(ref, small), ref))
        far = size[rep](rotation_difference(rep, quat_mul(ref, large), ref))
        assert (far > near).all(), rep


def test_the_pose_rewards_are_largest_at_the_target_and_progress_needs_both_errors(rot6d_env):
    env, cmd = rot6d_env, rot6d_env.command("ee_pose")
    rewards = env.reward_manager.terms
    assert set(rewards) >= {"pose_tracking", "pose_progress"} and "keypoint_tracking" not in rewards
    env.reset()
    s = env.state
    # world 0: the target at the EE itself; world 1: 10 cm and 0.3 rad away
    offset = quat_from_euler_xyz(torch.tensor([0.3]), torch.zeros(1), torch.zeros(1))
    pos = s.ee_pos_w.clone()
    pos[1, 2] += 0.1
    quat = s.ee_quat_w.clone()
    quat[1] = quat_mul(quat[1:2], offset)[0]
    cmd.set_targets(pos, quat)
    cmd.update(0.0)
    cmd.in_window.fill_(True)
    from wbpose.tasks.pose_tracking.mdp.rewards import pose_tracking

    value = pose_tracking(env, std=0.15)
    assert value[0].item() == pytest.approx(1.0 / cmd.reward_window_s, rel=1e-4)
    assert value[1].item() == pytest.approx(math.exp(-(0.1 + 0.3) / 0.15) / cmd.reward_window_s, rel=1e-2)
    # progress: both errors below their best pays their summed gain; one alone pays nothing
    cmd.best_pose_error.copy_(torch.tensor([[0.2, 0.5], [0.05, 0.5]]))
    cmd.update(0.0)
    assert cmd.pose_progress[0].item() == pytest.approx(0.2 + 0.5, abs=1e-4)
    assert cmd.pose_progress[1].item() == 0.0  # position 0.1 m is worse than its best 0.05
    torch.testing.assert_close(cmd.best_pose_error[1], torch.tensor([0.05, 0.5]))
    assert cmd.best_pose_error[0].max().item() < 1e-3


def test_an_unknown_representation_and_the_integrator_with_another_are_refused():
    with pytest.raises(ValueError, match="unknown representation 'quat'"):
        _env("quat")
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs, cfg.device = 2, "cpu"
    cfg.commands["ee_pose"].params.update(representation="euler", integral_gain=1.0)
    with pytest.raises(ValueError, match="integral term moves observed keypoints"):
        ManagerBasedRLEnv(cfg)


@pytest.mark.parametrize("representation", ["quaternion", "euler", "rot6d"])
def test_deploy_builds_each_representations_command_as_the_env_does(representation):
    """policy.json states the representation; deploy.py's observation of it, from the same state
    on C MuJoCo, is the env's."""
    from pathlib import Path

    import mujoco
    import numpy as np

    from wbpose.apps.deploy import ObservationBuilder, Robot, check_contract
    from wbpose.export import policy_metadata

    env = _env(representation)
    env.set_training(False)
    for _ in range(5):  # off the reset pose
        env.step(0.3 * torch.ones(env.num_envs, env.num_actions))
    env.set_training(False)
    meta = policy_metadata(env, "pose_tracking_flat", None)
    assert meta["command"]["representation"]["name"] == representation
    check_contract(meta, Path("policy.pt"))
    robot = Robot(Path(env.robot.mjcf), meta)
    robot.data.qpos[:] = env.sim.qpos[0].double().numpy()
    robot.data.qvel[:] = env.sim.qvel[0].double().numpy()
    mujoco.mj_forward(robot.model, robot.data)
    cmd = env.command("ee_pose")
    target = (cmd.target_pos_w[0].double().numpy(), cmd.target_quat_w[0].double().numpy())
    build = ObservationBuilder(meta)
    obs = build(robot, np.zeros(env.num_actions), build.keypoints_w(*target), target)
    (row,) = [r for r in meta["observation"]["layout"] if r["name"] == "pose_error"]
    lo, hi = row["slice"]
    np.testing.assert_allclose(obs[lo:hi], env.get_observations()["policy"][0, lo:hi].double().numpy(), atol=2e-4)
