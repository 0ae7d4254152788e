"""The pose_tracking task: keypoint math, the target sampler, observation and action shapes."""

import math

import pytest
import torch

from wbpose.tasks.pose_tracking.mdp.commands import cube_keypoints
from wbpose.tasks.pose_tracking.workspace import WorkspaceSampler
from wbpose.utils.math import quat_apply, quat_apply_inverse, quat_error_angle, quat_from_euler_xyz, quat_mul

ALL = torch.ones(4, dtype=torch.bool)


def restart(env):
    env.reset()


def test_the_keypoints_are_three_non_collinear_cube_vertices():
    kp = cube_keypoints(0.3)
    assert kp.shape == (3, 3)
    assert torch.allclose(kp.abs(), torch.full((3, 3), 0.15))
    assert torch.linalg.matrix_rank(torch.stack((kp[1] - kp[0], kp[2] - kp[0]))) == 2


def test_equal_poses_give_zero_errors(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    s = pose_env.state
    cmd.set_targets(s.ee_pos_w, s.ee_quat_w)
    assert torch.allclose(cmd.keypoint_dist, torch.zeros(4, 3), atol=1e-6)
    assert torch.allclose(cmd.keypoint_error_b, torch.zeros(4, 9), atol=1e-6)
    assert torch.allclose(quat_error_angle(s.ee_quat_w, cmd.target_quat_w), torch.zeros(4), atol=1e-3)


def test_a_known_offset_and_rotation_give_the_right_errors(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    s = pose_env.state
    # 10 cm along world x: every keypoint 10 cm away, in the base frame that is R_b^T (0.1, 0, 0)
    cmd.set_targets(s.ee_pos_w + torch.tensor([0.1, 0.0, 0.0]), s.ee_quat_w)
    assert torch.allclose(cmd.keypoint_dist, torch.full((4, 3), 0.1), atol=1e-5)
    expect = quat_apply_inverse(s.base_quat_w, torch.tensor([0.1, 0.0, 0.0]).expand(4, 3))
    assert torch.allclose(cmd.keypoint_error_b.view(4, 3, 3), expect[:, None, :].expand(4, 3, 3), atol=1e-5)
    # 90 deg about the EE's own z: each vertex moves by sqrt(2) * its distance to the z axis
    qz = quat_from_euler_xyz(torch.zeros(4), torch.zeros(4), torch.full((4,), math.pi / 2))
    cmd.set_targets(s.ee_pos_w, quat_mul(s.ee_quat_w, qz))
    assert torch.allclose(cmd.keypoint_dist, torch.full((4, 3), 0.3), atol=1e-5)
    assert torch.allclose(quat_error_angle(s.ee_quat_w, cmd.target_quat_w), torch.full((4,), math.pi / 2), atol=1e-4)


def test_the_integral_term_moves_the_observed_targets_of_near_keypoints_and_restarts_with_each_command(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    s = pose_env.state
    assert cmd.integral_gain == 0.0  # off in the task (training)
    shift = torch.tensor([[0.02, 0.0, 0.0], [0.0, -0.03, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0]])
    saved = cmd.integral_gain, cmd.integral_start_s
    try:
        cmd.integral_gain, cmd.integral_start_s = 2.0, 0.0
        cmd.set_targets(s.ee_pos_w + shift, s.ee_quat_w)
        dt, steps = pose_env.step_dt, 5
        for _ in range(steps):  # no physics step: the keypoints stay, the errors are the shifts
            cmd.update(dt)
        err = cmd.target_keypoints_w - cmd.keypoints_w
        expect = torch.zeros(4, 3, 3)
        expect[:2] = steps * 2.0 * dt * err[:2]  # worlds 0-1 within 5 cm; world 2 20 cm off: none
        assert torch.allclose(cmd.target_offset_w, expect, atol=1e-6)
        assert cmd.target_offset_w[0, :, 0].abs().min() > 0.003
        assert torch.allclose(cmd.keypoint_dist, shift.norm(dim=-1, keepdim=True).expand(4, 3), atol=1e-5)  # measured: unmoved
        observed = quat_apply(s.base_quat_w[:, None, :].expand(4, 3, 4), cmd.keypoint_error_b.view(4, 3, 3))
        assert torch.allclose(observed, err + expect, atol=1e-5)
        for _ in range(200):  # held at integral_limit
            cmd.update(dt)
        length = cmd.target_offset_w.norm(dim=-1)
        assert torch.allclose(length[:2], torch.full((2, 3), cmd.integral_limit), atol=1e-5)
        assert torch.all(length[2] == 0.0) and torch.all(length[3] < 1e-5)  # far off: none; on target: ~0
        cmd.resample(torch.tensor([True, False, False, False]))
        assert torch.all(cmd.target_offset_w[0] == 0.0) and torch.all(cmd.target_offset_w[1].norm(dim=-1) > 0.04)
    finally:
        cmd.integral_gain, cmd.integral_start_s = saved
        cmd.target_offset_w.zero_()


def test_the_integral_term_waits_for_its_start_and_refuses_bad_settings(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    s = pose_env.state
    saved = cmd.integral_gain
    try:
        cmd.integral_gain = 1.0  # start at the task's 1 s: 50 steps at 50 Hz
        cmd.set_targets(s.ee_pos_w + torch.tensor([0.01, 0.0, 0.0]), s.ee_quat_w)
        for _ in range(round(cmd.integral_start_s / pose_env.step_dt) - 1):
            cmd.update(pose_env.step_dt)
        assert torch.all(cmd.target_offset_w == 0.0)
        cmd.update(pose_env.step_dt)
        cmd.update(pose_env.step_dt)
        assert torch.all(cmd.target_offset_w[..., 0] > 0.0)
    finally:
        cmd.integral_gain = saved
        cmd.target_offset_w.zero_()
    from wbpose.tasks.pose_tracking.mdp.commands import KeypointPoseCommand

    with pytest.raises(ValueError, match="integral_gain >= 0"):
        KeypointPoseCommand(pose_env, integral_gain=-1.0)
    with pytest.raises(ValueError, match="integral_limit, integral_max_error > 0"):
        KeypointPoseCommand(pose_env, integral_limit=0.0)


def test_hard_command_replay_stores_far_off_targets_and_draws_them_again_in_training_only(pose_env):
    from wbpose.tasks.pose_tracking.mdp.commands import KeypointPoseCommand
    from wbpose.utils.math import quat_conj, yaw_quat

    restart(pose_env)
    env, cmd = pose_env, pose_env.command("ee_pose")
    assert cmd.replay_probability == 0.0  # off in the task

    def rel_pose(pos_w, quat_w):  # a target in its episode's start heading frame
        heading = yaw_quat(env.reset_base_quat_w)
        return (quat_apply_inverse(heading, pos_w - env.reset_base_pos_w),
                quat_mul(quat_conj(heading), quat_w))

    saved = (cmd.replay_probability, cmd.replay_min_error, env.training_flag.clone(),
             env.reset_base_quat_w.clone(), cmd._rng_states.clone())
    try:
        cmd.replay_probability, cmd.replay_min_error = 1.0, 0.05
        env.training_flag.fill_(True)
        hard_pos, hard_quat = rel_pose(cmd.target_pos_w, cmd.target_quat_w)
        cmd.just_completed.fill_(True)
        cmd.last["pos_window"].copy_(torch.tensor([0.10, 0.01, 0.20, 0.04]))  # worlds 0 and 2 ended far off
        cmd._store_hard()
        assert int(cmd.replay_pushed) == 2
        assert torch.allclose(cmd._replay_pos[:2], hard_pos[[0, 2]], atol=1e-6)
        assert torch.allclose(cmd._replay_quat[:2], hard_quat[[0, 2]], atol=1e-6)
        cmd.just_completed.fill_(False)
        cmd._store_hard()  # nothing completed: nothing stored
        assert int(cmd.replay_pushed) == 2

        # new episodes facing elsewhere: the stored poses come back in each world's new heading frame
        turn = torch.tensor([math.cos(0.6), 0.0, 0.0, math.sin(0.6)])
        env.reset_base_quat_w.copy_(quat_mul(turn.expand(4, 4), env.reset_base_quat_w))
        before = int(cmd.replayed)
        drawn = []
        for _ in range(10):
            cmd.resample(ALL)
            pos, quat = rel_pose(cmd.target_pos_w, cmd.target_quat_w)
            err = (pos[:, None, :] - hard_pos[None, [0, 2]]).norm(dim=-1)
            which = err.argmin(-1)
            assert err.min(-1).values.max() < 1e-4
            assert quat_error_angle(quat, hard_quat[[0, 2]][which]).max() < 1e-3
            drawn.append(which)
        assert int(cmd.replayed) - before == 40
        assert set(torch.cat(drawn).tolist()) == {0, 1}  # both stored poses drawn

        # out of training (play): no replay, and the kernel's random stream as with replay off
        env.training_flag.fill_(False)
        states = cmd._rng_states.clone()
        cmd.resample(ALL)
        off = cmd.target_pos_w.clone()
        assert (rel_pose(off, cmd.target_quat_w)[0][:, None, :] - hard_pos[None, [0, 2]]).norm(dim=-1).min() > 1e-3
        cmd._rng_states.copy_(states)
        cmd.replay_probability = 0.0
        cmd.resample(ALL)
        assert torch.equal(cmd.target_pos_w, off)
        assert int(cmd.replayed) - before == 40
    finally:
        cmd.replay_probability, cmd.replay_min_error = saved[0], saved[1]
        env.training_flag.copy_(saved[2])
        env.reset_base_quat_w.copy_(saved[3])
        cmd._rng_states.copy_(saved[4])
        cmd.replay_pushed.zero_()
        restart(env)

    # a full ring keeps the newest poses
    ring = KeypointPoseCommand(env, replay_probability=0.5, replay_buffer_size=2)
    saved_flag = env.training_flag.clone()
    try:
        env.training_flag.fill_(True)
        ring.just_completed.fill_(True)
        ring.target_pos_w.copy_(env.reset_base_pos_w + torch.arange(4.0)[:, None])
        for far in ([1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]):  # worlds 0, 1 into slots 0, 1; then 2, 3 over them
            ring.last["pos_window"].copy_(torch.tensor(far))
            ring._store_hard()
        newest = rel_pose(ring.target_pos_w, ring.target_quat_w)[0][[2, 3]]
        assert int(ring.replay_pushed) == 4 and torch.allclose(ring._replay_pos[:2], newest, atol=1e-6)
    finally:
        env.training_flag.copy_(saved_flag)
    for bad, match in (({"replay_probability": 1.5}, "0 <= replay_probability <= 1"),
                       ({"replay_min_error": 0.0}, "replay_min_error > 0"),
                       ({"replay_buffer_size": 0}, "replay_buffer_size >= 1")):
        with pytest.raises(ValueError, match=match):
            KeypointPoseCommand(env, **bad)


def draw_targets(env, sampler, draws, offsets=None):
    """(draws * N) targets from the command's resampling kernel with ``sampler`` swapped in."""
    cmd = env.command("ee_pose")
    saved = cmd.sampler, cmd._offset_lo.clone(), cmd._offset_span.clone()
    pos, quat = [], []
    try:
        cmd.sampler = sampler
        if offsets is not None:
            cmd._offset_lo.fill_(offsets)
            cmd._offset_span.zero_()
        for _ in range(draws):
            cmd.resample(ALL)
            pos.append(cmd.target_pos_w.clone())
            quat.append(cmd.target_quat_w.clone())
    finally:
        cmd.sampler = saved[0]
        cmd._offset_lo.copy_(saved[1])
        cmd._offset_span.copy_(saved[2])
    return torch.cat(pos), torch.cat(quat)


def test_the_body_transform_stays_in_its_ranges_and_targets_follow_the_start_heading(pose_env):
    restart(pose_env)
    # a workspace of one pose at the base origin exposes the body transform alone
    pos, quat = draw_targets(pose_env, WorkspaceSampler(torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0, 0.0]])), 125)
    from wbpose.utils.math import yaw_quat

    heading = yaw_quat(pose_env.reset_base_quat_w).repeat(125, 1)
    rel = quat_apply_inverse(heading, pos - pose_env.reset_base_pos_w.repeat(125, 1))
    assert rel[..., :2].abs().max() <= 0.2 + 1e-5
    assert rel[..., 2].min() >= -0.3 - 1e-5 and rel[..., 2].max() <= 0.1 + 1e-5
    assert rel[..., :2].abs().max() > 0.15 and rel[..., 2].min() < -0.25  # the range is used, not a corner of it
    q_rel = quat_mul(torch.cat((heading[..., :1], -heading[..., 1:]), -1), quat)
    w, x, y, z = q_rel.unbind(-1)
    roll = torch.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = torch.asin((2 * (w * y - z * x)).clamp(-1, 1))
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    for angle in (roll, pitch, yaw):
        assert angle.abs().max() <= math.pi / 6 + 1e-4
        assert angle.abs().max() > math.pi / 6 * 0.8


def test_the_kernel_draws_rings_uniformly_then_a_pose_of_the_ring(pose_env):
    restart(pose_env)
    # 4 poses: three in the inner ring, one far out; no body transform, targets = poses (+ start)
    poses = torch.tensor([[0.05, 0.0, 0.5], [0.0, 0.05, 0.5], [-0.05, 0.0, 0.5], [1.0, 0.0, 0.5]])
    quats = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(4, 4)
    sampler = WorkspaceSampler(poses, quats, num_bins=5)
    pos, _ = draw_targets(pose_env, sampler, 400, offsets=0.0)
    from wbpose.utils.math import yaw_quat

    heading = yaw_quat(pose_env.reset_base_quat_w).repeat(400, 1)
    rel = quat_apply_inverse(heading, pos - pose_env.reset_base_pos_w.repeat(400, 1))
    which = (rel[:, None, :] - poses[None]).norm(dim=-1).argmin(-1)
    assert ((rel - poses[which]).norm(dim=-1) < 1e-4).all()  # only stored poses come out
    share = torch.bincount(which, minlength=4).float() / len(which)
    # ring of 3 poses and ring of 1 pose, each half of the draws; 1600 draws: sd ~1.3 %
    assert abs(share[3] - 0.5) < 0.05
    assert (share[:3] - 1 / 6).abs().max() < 0.05


def test_targets_below_the_ground_margin_are_replaced_by_a_safe_pose_and_counted(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    before = int(cmd.fallbacks)
    saved = cmd.min_height
    try:
        cmd.min_height = 10.0  # nothing can satisfy it
        cmd.resample(ALL)
    finally:
        cmd.min_height = saved
    assert int(cmd.fallbacks) - before == 4
    expect = pose_env.reset_base_pos_w + quat_apply(pose_env.reset_base_quat_w, cmd.fallback_pos_b.expand(4, 3))
    assert torch.allclose(cmd.target_pos_w, expect, atol=1e-5)
    restart(pose_env)


def test_targets_are_fixed_in_the_world_and_observed_in_the_base_frame(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    target = cmd.target_pos_w.clone()
    for _ in range(3):
        pose_env.step(torch.zeros(4, 18))
    assert torch.equal(cmd.target_pos_w, target)
    s = pose_env.state
    diff = cmd.target_keypoints_w - cmd.keypoints_w
    expect = quat_apply_inverse(s.base_quat_w[:, None, :], diff).reshape(4, 9)
    assert torch.allclose(pose_env.get_observations()["policy"][:, 45:54], expect, atol=1e-5)


def test_observation_is_54_values_and_action_18(pose_env):
    restart(pose_env)
    pose_env.set_training(False)
    obs = pose_env.get_observations()
    assert obs["policy"].shape == (4, 54)
    assert pose_env.num_actions == 18
    names = [row["name"] for row in pose_env.observation_manager.layout("policy")]
    assert names == ["projected_gravity", "base_lin_vel", "base_ang_vel", "joint_pos", "last_action", "keypoint_error"]
    # standing at q_def: gravity straight down in the base frame, joints at zero offset
    assert torch.allclose(obs["policy"][:, 0:3], torch.tensor([0.0, 0.0, -1.0]).expand(4, 3), atol=1e-3)
    assert obs["policy"][:, 9:27].abs().max() < 1e-5


def test_the_critic_sees_the_command_phase_and_the_closest_distances_so_far(pose_env):
    restart(pose_env)
    names = [row["name"] for row in pose_env.observation_manager.layout("critic")]
    assert names[-2:] == ["command_phase", "keypoint_best_dist"]
    cmd = pose_env.command("ee_pose")
    closest = cmd.keypoint_dist.clone()
    phases = []
    for _ in range(5):
        obs, *_ = pose_env.step(torch.linspace(-2, 2, 18).expand(4, 18))  # the arm swings: distances move
        closest = torch.minimum(closest, cmd.keypoint_dist)
        phases.append(obs["critic"][:, -4])
        assert torch.allclose(obs["critic"][:, -3:], closest, atol=1e-6)
    dt = pose_env.step_dt
    expect = torch.arange(1, 6) * dt / cmd.resampling_time_s
    assert torch.allclose(torch.stack(phases)[:, 0], expect, atol=1e-6)
    cmd.resample(ALL)
    obs, *_ = pose_env.step(torch.zeros(4, 18))
    assert torch.allclose(obs["critic"][:, -4], torch.full((4,), dt / cmd.resampling_time_s), atol=1e-6)


def test_the_action_sets_pd_targets_half_the_action_plus_q_def(pose_env):
    restart(pose_env)
    a = torch.linspace(-1, 1, 18).expand(4, 18)
    pose_env.step(a)
    q_def = torch.tensor(pose_env.robot.default_joint_pos)
    assert torch.allclose(pose_env.sim.ctrl, 0.5 * a + q_def, atol=1e-6)


def test_tracking_reward_is_paid_only_in_the_last_two_seconds_of_a_command(pose_env):
    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    tracking = pose_env.reward_manager.terms["keypoint_tracking"]
    window_steps = []
    for step in range(1, int(4.0 / pose_env.step_dt) + 1):
        pose_env.step(torch.zeros(4, 18))
        if step == int(4.0 / pose_env.step_dt):
            break
        if bool(cmd.in_window[0]):
            window_steps.append(step)
        if step < int(2.0 / pose_env.step_dt):
            assert tracking(pose_env).abs().max() == 0.0
    assert window_steps[0] == int(2.0 / pose_env.step_dt) + 1
    assert len(window_steps) == int(2.0 / pose_env.step_dt) - 1  # plus the final step, where it resamples


def test_a_world_whose_physics_goes_non_finite_is_reset_and_counted(pose_env):
    restart(pose_env)
    before = int(pose_env.unstable_count)
    pose_env.step(torch.zeros(4, 18))  # one ordinary step into the episode sums
    rm = pose_env.reward_manager
    sums = {name: v[1].item() for name, v in rm.episode_sums.items()}
    seconds = (int(pose_env.episode_length_buf[1]) + 1) * pose_env.step_dt
    pose_env.sim.qvel[1, 8] = float("nan")
    obs, rew, dones, extras = pose_env.step(torch.zeros(4, 18))
    assert dones.tolist() == [False, True, False, False]
    assert bool(extras["terminated"][1]) and not bool(extras["time_outs"][1])
    assert int(pose_env.unstable_count) == before + 1
    assert torch.isfinite(rew).all() and all(torch.isfinite(v).all() for v in obs.values())
    assert rew[1] == 0.0
    # the episode's log is its sums up to the step before: the diverged step adds nothing to it
    assert any(v != 0.0 for v in sums.values())
    for name, v in rm.last_episode.items():
        assert v[1].item() * seconds == pytest.approx(sums[name], rel=1e-5, abs=1e-7), name
    assert torch.isfinite(pose_env.sim.qpos).all() and pose_env.episode_length_buf[1] == 0


def test_worlds_past_the_configured_speed_bounds_are_unstable(pose_env):
    restart(pose_env)
    # the fixture's env.sim.max_speed 500 and max_base_speed 15
    qvel = pose_env.sim.qvel
    qvel[0, :3] = torch.tensor([10.0, 0.0, -10.0])  # the base at 14.1 m/s: under
    qvel[1, :3] = torch.tensor([0.0, 12.0, 10.0])  # 15.6 m/s: thrown
    qvel[2, 10] = 600.0  # a joint, finite but diverging
    assert pose_env.sim.unstable().tolist() == [False, True, True, False]
    before = int(pose_env.unstable_count)
    _, rew, dones, _ = pose_env.step(torch.zeros(4, 18))
    assert dones[1] and dones[2] and rew[1] == 0.0 and rew[2] == 0.0
    assert int(pose_env.unstable_count) == before + 2
    restart(pose_env)


def test_the_state_kernel_matches_the_torch_formulas(pose_env):
    """RobotState.update() (one Warp kernel) against the same quantities written in torch."""
    from wbpose.utils.math import normalize

    restart(pose_env)
    for _ in range(5):  # a moving, tilted robot: random targets and a push
        pose_env.step(torch.rand(4, 18) * 2 - 1)
    sim, s = pose_env.sim, pose_env.state
    sim.qvel[:, :6] += torch.randn(4, 6)
    sim.qpos[:, 3:7] = normalize(sim.qpos[:, 3:7] + 0.2 * torch.randn(4, 4))
    sim.forward()
    s.update()
    q = sim.qpos[:, 3:7]
    torch.testing.assert_close(s.base_pos_w, sim.qpos[:, :3])
    torch.testing.assert_close(s.base_quat_w, q)
    torch.testing.assert_close(s.base_lin_vel_b, quat_apply_inverse(q, sim.qvel[:, :3]), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(s.base_ang_vel_b, sim.qvel[:, 3:6])
    gravity = quat_apply_inverse(q, torch.tensor([0.0, 0.0, -1.0]).expand(4, 3))
    torch.testing.assert_close(s.projected_gravity_b, gravity, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(s.joint_pos, sim.qpos[:, 7:25])
    torch.testing.assert_close(s.joint_vel, sim.qvel[:, 6:24])
    torch.testing.assert_close(s.ee_pos_w, sim.view("site_xpos")[:, sim.ee_site_id])
    site_q = torch.as_tensor(sim.mjm.site_quat[sim.ee_site_id], dtype=torch.float32)
    ee_q = quat_mul(sim.view("xquat")[:, sim.ee_body_id], site_q.expand(4, 4))
    torch.testing.assert_close(s.ee_quat_w, ee_q, atol=1e-6, rtol=1e-5)
    restart(pose_env)


def test_the_command_update_kernel_matches_the_torch_formulas(pose_env):
    """KeypointPoseCommand.update() (one Warp kernel): distances, progress and errors."""
    from wbpose.utils.math import transform_points

    restart(pose_env)
    cmd, s = pose_env.command("ee_pose"), pose_env.state
    best = cmd.best_dist.clone()
    best[0] = 0.0  # world 0 was closer before: no progress there
    cmd.best_dist.copy_(best)
    pose_env.step(torch.rand(4, 18) * 2 - 1)  # the step's update ran on the new state
    # recompute from the state the kernel saw: keypoints are the EE pose's, errors the targets'
    kp = transform_points(s.ee_pos_w, s.ee_quat_w, cmd.keypoints_ee)
    torch.testing.assert_close(cmd.keypoints_w, kp, atol=1e-5, rtol=1e-5)
    d = (cmd.target_keypoints_w - kp).norm(dim=-1)
    torch.testing.assert_close(cmd.keypoint_dist, d, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(cmd.progress, (best - d).clamp(min=0).sum(-1) / 3, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(cmd.best_dist, torch.minimum(best, d), atol=1e-5, rtol=1e-5)
    assert cmd.progress[0] == 0.0
    torch.testing.assert_close(cmd.pos_error, (s.ee_pos_w - cmd.target_pos_w).norm(dim=-1), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(cmd.rot_error, quat_error_angle(s.ee_quat_w, cmd.target_quat_w), atol=1e-4, rtol=1e-4)
    restart(pose_env)


def test_the_step_joint_acceleration_is_the_velocity_change_over_the_policy_step(pose_env):
    from wbpose.envs.mdp.rewards import JointAccStepL2

    restart(pose_env)
    term, s = JointAccStepL2(pose_env), pose_env.state
    torch.manual_seed(0)
    for _ in range(2):
        prev = s.joint_vel.clone()
        pose_env.step(torch.randn(4, 18))
        expect = ((s.joint_vel - prev) / pose_env.step_dt).square().sum(-1)
        assert torch.allclose(term(pose_env), expect, rtol=1e-5) and bool((expect > 0).all())
    # a step the term does not see, then world 0 is reset: it starts again from the velocity
    # of the moment, the others still compare with the velocity of two steps ago
    two_ago = s.joint_vel.clone()
    pose_env.step(torch.randn(4, 18))
    now = s.joint_vel.clone()
    term.reset(torch.tensor([True, False, False, False]))
    pose_env.step(torch.randn(4, 18))
    value = term(pose_env)
    dt = pose_env.step_dt
    assert torch.allclose(value[0], ((s.joint_vel[0] - now[0]) / dt).square().sum(), rtol=1e-5)
    assert torch.allclose(value[1:], ((s.joint_vel[1:] - two_ago[1:]) / dt).square().sum(-1), rtol=1e-5)


def test_feet_contact_pays_only_with_all_feet_down_and_max_force_caps_each_foot():
    from types import SimpleNamespace

    from wbpose.envs.mdp.rewards import feet_contact_force

    # world 0: a stance; 1: one foot in the air; 2: one foot with a solver spike of 700 kN
    forces = torch.zeros(3, 4, 3)
    forces[..., 2] = torch.tensor([[150.0, 160.0, 170.0, 180.0],
                                   [150.0, 160.0, 0.5, 180.0],
                                   [150.0, 160.0, 170.0, 7.0e5]])
    env = SimpleNamespace(state=SimpleNamespace(foot_forces_w=forces))
    paper = feet_contact_force(env, threshold=1.0)
    assert torch.allclose(paper, torch.tensor([656.0, 0.0, 477.0 + 7.0e5 - 1.0]))
    capped = feet_contact_force(env, threshold=1.0, max_force=1000.0)
    assert torch.allclose(capped, torch.tensor([656.0, 0.0, 477.0 + 999.0]))


def test_arm_body_contact_costs_only_the_world_whose_arm_is_on_its_body(make_sim, alma_model):
    from types import SimpleNamespace

    from wbpose import tasks
    from wbpose.envs.mdp.rewards import arm_body_contact

    # off in the task (weight 0: never evaluated), on by its weight key
    assert tasks.get("pose_tracking").env_cfg().rewards["arm_body_contact"].weight == 0.0
    sim = make_sim(3)
    env = SimpleNamespace(sim=sim)
    qpos = sim.home_qpos_t.expand(3, -1).clone()
    for joint, value in (("SH_FLE", 1.6), ("EL_FLE", 3.0)):  # world 2's forearm folded into the trunk
        qpos[2, int(alma_model.jnt_qposadr[alma_model.joint(joint).id])] = value
    sim.reset(torch.ones(3, dtype=torch.bool), qpos=qpos, ctrl=qpos[:, sim.joint_qpos_slice()])
    sim.step()
    value = arm_body_contact(env)
    assert value.dtype == torch.float32 and value.tolist() == [0.0, 0.0, 1.0]


def test_the_logged_medians_ignore_a_far_off_world_that_moves_the_means(pose_env):
    cmd = pose_env.command("ee_pose")
    saved = (cmd._last.clone(), cmd.has_completed.clone())
    try:
        cmd.has_completed[:] = torch.tensor([True, True, True, False])
        cmd.last["pos_window"][:] = torch.tensor([0.02, 0.03, 400.0, 0.01])  # world 2 was thrown
        cmd.last["rot_window"][:] = torch.tensor([0.1, 0.2, 3.0, 0.0])
        log = cmd.log()
        assert log["Metrics/position_error_window_m"].item() == pytest.approx(400.05 / 3)
        assert log["Metrics/position_error_window_median_m"].item() == pytest.approx(0.03)
        assert log["Metrics/orientation_error_window_median_deg"].item() == pytest.approx(math.degrees(0.2))
        cmd.has_completed[:] = False
        assert cmd.log()["Metrics/position_error_window_median_m"].item() == 0.0  # none completed yet
    finally:
        cmd._last.copy_(saved[0])
        cmd.has_completed.copy_(saved[1])


def test_play_records_each_fall_with_its_command_its_time_in_it_and_its_cause(pose_env):
    """play.py's rollout on legs driven splayed: every world falls within 3 s, in its first command
    (no command completes before 4 s). Each fall is recorded once, with the command index and the
    time into it that the world had in the step it fell (read here before each step), the failure
    term that ended it, and its terrain; the printed report counts the causes."""
    from wbpose.apps.play import format_report, rollout

    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    before = []

    def splayed(obs):
        before.append((cmd.command_index.clone(), cmd.time_in_command.clone()))
        action = torch.zeros(4, 18)
        action[:, :12] = 3.0 * torch.tensor([1.0, -1.0, 1.0] * 4)
        return action

    report = rollout(pose_env, splayed, episodes=1, max_steps=150)
    before.append((cmd.command_index.clone(), cmd.time_in_command.clone()))
    falls = report["per_failure"]
    assert report["failures"] == 4 and sorted(falls["world"]) == [0, 1, 2, 3] and report["commands"] == 0
    for w, command, t, cause, terrain in zip(*(falls[k] for k in ("world", "command", "time_in_command_s",
                                                                   "cause", "terrain"))):
        step = next(k for k in range(len(before) - 1) if before[k + 1][0][w] != before[k][0][w])
        assert command == int(before[step][0][w])
        assert t == pytest.approx(float(before[step][1][w]) + pose_env.step_dt, abs=1e-5) and 0 < t < 3.0
        assert cause in ("base_contact", "knee_contact", "base_contact+knee_contact") and terrain == "flat"
    assert falls["place"] == [1, 1, 1, 1]  # each fell in its episode's first command
    counts = {c: falls["cause"].count(c) for c in set(falls["cause"])}
    line = format_report({**report, "position_error_window_cm": {"mean": 0, "median": 0, "p90": 0},
                          "orientation_error_window_deg": {"mean": 0, "median": 0, "p90": 0},
                          "position_error_final_cm": {"mean": 0, "median": 0, "p90": 0},
                          "orientation_error_final_deg": {"mean": 0, "median": 0, "p90": 0}}).splitlines()[0]
    assert line.endswith("(" + ", ".join(f"{c} {n}" for c, n in sorted(counts.items())) + ")")


def test_play_numbers_each_command_by_its_place_in_the_episode_again_from_1_after_a_fall(pose_env):
    """With 0.2 s commands, a world completes one every 10 steps. The legs driven splayed from step
    35 make each world fall once, in a later command; from its reset it stands again. Each world's
    completed commands are numbered 1, 2, 3, ... up to its fall, the fall takes the next number,
    and the commands after the fall are numbered from 1 again."""
    from wbpose.apps.play import rollout

    restart(pose_env)
    cmd = pose_env.command("ee_pose")
    saved = cmd.resampling_time_s
    fallen = torch.zeros(4, dtype=torch.bool)
    steps = [0]

    drawn = {}  # (world, command index) -> its target and the reset base pose, as the step before saw them
    # episodes that started turned by 0.7 rad (until their fall's reset): the heading frame turns with them
    pose_env.reset_base_quat_w.copy_(torch.tensor([math.cos(0.35), 0.0, 0.0, math.sin(0.35)]).expand(4, 4))

    def splay_once(obs):
        for w in range(4):
            drawn[(w, int(cmd.command_index[w]))] = (cmd.target_pos_w[w].tolist(), pose_env.reset_base_pos_w[w].tolist(),
                                                     pose_env.reset_base_quat_w[w].tolist(), cmd.target_quat_w[w].tolist())
        if steps[0] > 35:
            fallen.logical_or_(pose_env.episode_length_buf == 0)  # reset in the last step
        steps[0] += 1
        action = torch.zeros(4, 18)
        splay = (steps[0] > 35) & ~fallen
        action[splay, :12] = 3.0 * torch.tensor([1.0, -1.0, 1.0] * 4)
        return action

    try:
        cmd.resampling_time_s = 0.2
        report = rollout(pose_env, splay_once, episodes=2, max_steps=260)
    finally:
        cmd.resampling_time_s = saved
    per, falls = report["per_command"], report["per_failure"]
    assert sorted(falls["world"]) == [0, 1, 2, 3] and all(p > 3 for p in falls["place"])
    for w, fall_command, fall_place in zip(falls["world"], falls["command"], falls["place"]):
        mine = [(c, p) for ww, c, p in zip(per["world"], per["command"], per["place"]) if ww == w]
        before = [p for c, p in mine if c < fall_command]
        after = [p for c, p in mine if c > fall_command]
        assert before == list(range(1, len(before) + 1)) and fall_place == len(before) + 1
        assert len(after) >= 2 and after == list(range(1, len(after) + 1))
    # per_place sums up per_command's errors by place: its counts and means are those of the
    # commands with that place
    assert sorted(report["per_place"]) == sorted(str(p) for p in set(per["place"]))
    for place, entry in report["per_place"].items():
        errors = [e for e, p in zip(per["pos_window_cm"], per["place"]) if str(p) == place]
        assert entry["commands"] == len(errors)
        assert entry["position_error_window_cm"]["mean"] == pytest.approx(sum(errors) / len(errors), rel=1e-6)
    assert sum(e["commands"] for e in report["per_place"].values()) == report["commands"]
    # the tail shares count the same commands
    pos = per["pos_window_cm"]
    assert report["position_tail"] == {"over_5cm": sum(e > 5 for e in pos) / len(pos),
                                       "over_20cm": sum(e > 20 for e in pos) / len(pos)}
    # each target where it was drawn, in the heading frame of its episode's start: the world offset
    # from the reset base turned by minus that base's yaw (z unchanged), and the orientation the
    # heading's inverse times the world one, (cos, 0, 0, -sin)(yaw / 2) x q
    # (each fall's too, under per_failure: the target of the command it fell in)
    assert len(per["target_heading_m"]) == len(per["target_heading_quat"]) == report["commands"]
    assert len(falls["target_heading_m"]) == len(falls["target_heading_quat"]) == report["failures"]
    for w, c, got, got_q in zip(per["world"] + falls["world"], per["command"] + falls["command"],
                                per["target_heading_m"] + falls["target_heading_m"],
                                per["target_heading_quat"] + falls["target_heading_quat"]):
        target, base, (qw, qx, qy, qz), (tw, tx, ty, tz) = drawn[(w, c)]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        dx, dy, dz = (t - b for t, b in zip(target, base))
        want = (math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy, dz)
        assert got == pytest.approx(want, abs=1e-5)
        hc, hs = math.cos(yaw / 2.0), -math.sin(yaw / 2.0)
        want_q = (hc * tw - hs * tz, hc * tx - hs * ty, hc * ty + hs * tx, hc * tz + hs * tw)
        assert got_q == pytest.approx(want_q, abs=1e-5)


def test_play_names_a_world_reset_for_diverging_unstable(pose_env):
    """A world thrown faster than SimCfg.max_base_speed (15 m/s in this env) is reset as a failure
    with no failure term: its fall's cause reads "unstable", not an empty name."""
    from wbpose.apps.play import rollout

    restart(pose_env)
    pose_env.sim.qvel[0, 0] = 40.0  # the base's x velocity, m/s
    report = rollout(pose_env, lambda obs: torch.zeros(4, 18), episodes=1, max_steps=1)
    assert report["failures"] == 1 and report["per_failure"]["world"] == [0]
    assert report["per_failure"]["cause"] == ["unstable"]


def test_a_target_sequence_replaces_the_drawn_targets_command_by_command(pose_env):
    """Each episode's k-th command takes its world's k-th target (the last from then on), in the
    start heading frame, with keypoints and distances to match; None draws targets again."""
    cmd = pose_env.command("ee_pose")
    gen = torch.Generator().manual_seed(5)
    pos_h = torch.rand(4, 2, 3, generator=gen) - 0.5
    quat_h = torch.nn.functional.normalize(torch.rand(4, 2, 4, generator=gen) - 0.5, dim=-1)
    for bad in (pos_h[:3], pos_h[:, :, :2]):
        with pytest.raises(ValueError, match="a target sequence is"):
            cmd.set_target_sequence(bad, quat_h)
    cmd.set_target_sequence(pos_h, quat_h)
    try:
        restart(pose_env)  # a reset: the episode's first command
        got_pos, got_quat = cmd.targets_in_start_heading()
        torch.testing.assert_close(got_pos, pos_h[:, 0], atol=1e-5, rtol=0)
        torch.testing.assert_close(got_quat, quat_h[:, 0], atol=1e-5, rtol=0)
        from wbpose.utils.math import transform_points

        torch.testing.assert_close(cmd.target_keypoints_w,
                                   transform_points(cmd.target_pos_w, cmd.target_quat_w, cmd.keypoints_ee))
        torch.testing.assert_close(cmd.best_dist, (cmd.target_keypoints_w - cmd.keypoints_w).norm(dim=-1))
        for completed in (1.0, 3.0):  # the second command, then past the sequence's end
            cmd.episode_commands.fill_(completed)
            cmd.resample(ALL)
            torch.testing.assert_close(cmd.targets_in_start_heading()[0], pos_h[:, 1], atol=1e-5, rtol=0)
        mask = torch.tensor([True, False, False, False])
        cmd.episode_commands.fill_(0.0)
        cmd.resample(mask)  # only world 0 moves back to its first target
        got_pos = cmd.targets_in_start_heading()[0]
        torch.testing.assert_close(got_pos[0], pos_h[0, 0], atol=1e-5, rtol=0)
        torch.testing.assert_close(got_pos[1:], pos_h[1:, 1], atol=1e-5, rtol=0)
    finally:
        cmd.set_target_sequence(None)
    restart(pose_env)
    assert (cmd.targets_in_start_heading()[0] - pos_h[:, 0]).norm(dim=-1).min() > 1e-3  # drawn again


def test_distant_targets_are_farther_in_training_and_change_nothing_outside_it(pose_env):
    """far_probability=1: each resample keeps the farthest of far_candidates targets from the EE,
    in training; in evaluation, or at 0, the very stream of targets the sampler draws without it."""
    cmd = pose_env.command("ee_pose")
    restart(pose_env)
    states = cmd._rng_states.clone()

    def draws(far_p, training, n=150):
        cmd._rng_states.copy_(states)
        cmd.far_probability, cmd.far_candidates = far_p, 8
        pose_env.training_flag.fill_(training)
        pos = []
        try:
            for _ in range(n):
                cmd.resample(ALL)
                pos.append(cmd.target_pos_w.clone())
        finally:
            cmd.far_probability = 0.0
            pose_env.training_flag.fill_(False)
        return torch.stack(pos)

    plain = draws(0.0, True)
    torch.testing.assert_close(draws(1.0, False), plain)  # evaluation: untouched
    before = int(cmd.far_drawn.item())
    far = draws(1.0, True)
    assert int(cmd.far_drawn.item()) - before == 150 * 4
    ee = pose_env.state.ee_pos_w
    assert (far - ee).norm(dim=-1).mean() > 1.3 * (plain - ee).norm(dim=-1).mean()  # 1.55 x measured
