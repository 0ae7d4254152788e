"""Probes of where an exported tracking policy's error comes from (CPU, pose_tracking_flat,
no pushes or EE impulses, EE mass 1 kg; speeds excepted):

    python scripts/analysis/probe_policy.py shift [policy=policies/pose_tracking_alma.pt] [num_envs=96]
    python scripts/analysis/probe_policy.py joints [policy=...] [num_envs=64]
    python scripts/analysis/probe_policy.py time [policy=...] [num_envs=64] [noise_from=<checkpoint> | action_std=<std>]
    python scripts/analysis/probe_policy.py sag [policy=...] [num_envs=64] [mass=1.0]
    python scripts/analysis/probe_policy.py transform|gains|integral [policy=...] [num_envs=64|32|96]
    python scripts/analysis/probe_policy.py tail [policy=...] [num_envs=64] [mass=1.0] [arm_start=<share>]
    python scripts/analysis/probe_policy.py far [policy=...] [num_envs=64] [episodes=2] [threshold=10] [mass=1.0]
    python scripts/analysis/probe_policy.py falls [policy=...] [num_envs=64] [episodes=2] [mass=1.0] [before=1.0]
    python scripts/analysis/probe_policy.py stuck [policy=...] [num_envs=64] [noise_from=<checkpoint> | action_std=<std>]
    python scripts/analysis/probe_policy.py speeds [policy=...] [num_envs=48] [action_std=0.22]
    python scripts/analysis/probe_policy.py drift [policy=...] [num_envs=64] [commands=6] [mass=1.0] [disturb=1]

shift: 3 s on a target, then the target moved by 0 / 2 / 5 / 10 / 20 / 40 cm in a random
direction, 3 s more; prints how far the EE followed along the shift and the errors before and
after. A policy that follows small shifts but settles ~20 cm off has an error that is not a
missing reaction to the command.

joints: targets straight from the workspace (no body transform), so each target has the arm
configuration it was sampled with; prints, per arm joint, how far that configuration lies from
q_def and from the joints the policy ended at, and the errors binned by the largest travel of
the three rotation joints: whether far targets are the inaccurate ones.

time: the errors against the time since the command (0.25 s bins over the 4 s), and, in each
command's last 0.25 s, the orientation error as a rotation vector in the EE frame, per axis: whether
the policy is still converging when the command ends, and about which axis it is off. With
noise_from=<checkpoint>, the actions get the Gaussian noise of that checkpoint's action std (PPO's
sampling in the training rollouts): how far the noise moves the errors the training sees;
action_std=<std> gives every action that std instead (e.g. a fine-tuning's train.py action_std=);
noise_on=seen puts that noise on the observed last action alone, the actions applied staying the
policy's (whether noise helps through what the arm does or through what the policy is shown);
seed=<n> reseeds torch once the env is built (other noise; the commands come from the env's own
generator); env_seed=<n> (stuck) seeds the env: other commands.

sag: in each command's last 0.25 s, the EE pose the arm would have at its PD targets (forward
kinematics in C MuJoCo with the arm's joints set to the policy's targets, base and legs as they
are) against the pose it has: whether the error is the PD loop's lag and sag under gravity and
payload (the targets point closer to the goal than the arm gets) or in the targets themselves.

transform: the same policy on targets with one part of the body transform at a time (none, x-y
offset, z down, z up, roll-pitch-yaw, all of it: the task's sampling), 2 episodes each: which
part of the command distribution costs what.

gains: the policy's Jacobian at settled states (targets without body transform, 3.4 s into the
first command): d action / d joint position and d action / d previous action per arm joint, and
the norm of d action / d keypoint error. A proportional controller on joint position reads about
2 / 0 (q* = q + correction, action scale 0.5); an integrator on its own output 0 / 1.

integral: an outer integral loop on the command around the policy (the observed target moved by
k times the accumulated residual, position and rotation), k=0 / 0.02 / 0.05 per step: whether
feeding the residual back would close it, i.e. whether the policy responds consistently to a
shifted target at its settled pose.

tail: which commands make the mean: every completed command's window errors against what it
asked for (target distance and height from the start frame's origin, its orientation away from
q_def's EE orientation, how far the EE stood from it when it was drawn, its place in the
episode), the errors and the falls in quartiles of each, and what the worst 10 % share of the mean.
A command that ends in a fall (a termination) counts in the falls, not in the errors. With
arm_start=<share> (e.g. 1), that share of the episodes starts the arm in a stored workspace
configuration instead of q_def (the task's training-only arm_start event): the first command's
errors from any arm configuration.

far: the commands whose window position error is over threshold= cm against the rest, from
the state the step before each completed: base height against its start, base tilt, arm joints
within 0.05 rad of a range end, the target in the start frame (whether the tail is the body, an
end stop, or where the targets are).

falls: each episode that ends in a base or knee contact, over the before= seconds before it:
base tilt, whether it tips toward the side the EE reaches to, base height, feet in contact,
the fastest arm joint, the shoulder/elbow and leg drives against their torque limits, the EE's
reach and height, against the episodes that did not fall (medians): how the robot falls.

stuck: the samples of each command's last 0.25 s with more than 20 deg about one EE axis (or a
position error over 10 cm) against the rest, and their share of the error sums: how often each
arm joint is at its range's end, aims beyond it, or saturates its drive. noise_from= / action_std=
as for time: whether the training rollouts' noise meets the stuck states the deterministic policy does.

drift: episodes of commands= commands (4 s each; the task's episodes hold 3), one episode's
length: per place in the episode, the errors, the falls, and the stance at each command's end
(how far the feet and the base stand from where the episode started them, the base's drop, the
leg joints' distance from their reset angles): whether falls grow with the time the robot has
stood, as a stance that drifts would make them, or stay with the arm's moves. disturb=1 keeps
the task's pushes and EE impulses and draws the payload from U[0, 2] kg (the flat protocol's).

speeds: unlike the others, the rough mix with pushes, EE impulses and PPO-like action noise, one
episode: the largest base speed, base angular speed and joint speed reached (median, p99.9, max
over worlds and steps), which the unstable-world bounds must stay clear of.
"""

import math
import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

from wbpose import tasks
from wbpose.envs import ManagerBasedRLEnv
from wbpose.envs.initial_states import tilt_deg
from wbpose.tasks.pose_tracking import workspace
from wbpose.utils.math import normalize, quat_apply, quat_apply_inverse, quat_conj, quat_error_angle, quat_mul

NO_BODY_OFFSET = {"body_offset_xy": 0.0, "body_offset_z": (0.0, 0.0), "body_offset_rpy": 0.0}


def make_env(num_envs: int, resampling_time_s: float | None = None, body_transform: bool = True,
             mass: float = 1.0, body_offset: dict | None = None, seed: int | None = None,
             arm_start: float | None = None, episode_s: float | None = None, disturb: bool = False):
    """pose_tracking_flat on the CPU, without pushes or EE impulses, a fixed EE payload (kg),
    observation noise off (also scripts/analysis/oracle_reach.py's env); ``body_offset``: the command's
    body_offset_* params to use instead of the task's; ``seed``: the env's (other commands);
    ``arm_start``: that share of the resets starts the arm in a workspace configuration (the
    training-only arm_start event, on here; every world reset again so the first episode has it);
    ``episode_s``: the episode length instead of the task's 12 s; ``disturb``: keep the pushes and
    EE impulses, and the task's payload range instead of ``mass``."""
    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs, cfg.device = num_envs, "cpu"
    if seed is not None:
        cfg.seed = seed
    params = cfg.commands["ee_pose"].params
    if resampling_time_s is not None:
        params["resampling_time_s"] = resampling_time_s
    if not body_transform:
        params.update(NO_BODY_OFFSET)
    params.update(body_offset or {})
    if episode_s is not None:
        cfg.episode_length_s = episode_s
    if not disturb:
        for name in ("ee_impulse", "push_base"):
            cfg.events.pop(name)
        cfg.events["ee_mass"].params["mass_range"] = (mass, mass)
    if arm_start is not None:
        cfg.events["arm_start"].params["probability"] = arm_start
    env = ManagerBasedRLEnv(cfg)
    env.set_training(False)
    if arm_start:
        env.training_flag.fill_(True)
        env.reset(episode_ended=False)
    return env


def rotvec(q: torch.Tensor) -> torch.Tensor:
    """(N, 4) unit quaternions (w first) -> (N, 3) rotation vectors, axis x angle in [0, pi]."""
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
    n = q[:, 1:].norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return q[:, 1:] / n * 2.0 * torch.atan2(n, q[:, :1])


def quat_from_rotvec(v: torch.Tensor) -> torch.Tensor:
    half = v.norm(dim=-1, keepdim=True) / 2.0
    return torch.cat((half.cos(), v / (2.0 * half).clamp_min(1e-9) * half.sin()), dim=-1)


class StepBefore:
    """Copies of ``live()``'s tensors as the step before left them. A command that ends in a step
    has its successor drawn in that step, and a world that falls or times out is reset in it
    (target, start frame, joints), so what ended is read from here; ``update()`` last in each
    step's record."""

    def __init__(self, live):
        self._live = live
        self.values = [t.clone() for t in live()]

    def at(self, idx: torch.Tensor) -> list[torch.Tensor]:
        return [h[idx] for h in self.values]

    def update(self) -> None:
        for h, t in zip(self.values, self._live()):
            h.copy_(t)


def in_start_frame(target_pos, target_quat, start_pos, start_quat) -> tuple[torch.Tensor, torch.Tensor]:
    """A world-frame target pose in the frame of the episode's start (the command's frame)."""
    return quat_apply_inverse(start_quat, target_pos - start_pos), quat_mul(quat_conj(start_quat), target_quat)


class Rollout:
    """The policy stepping the env; ``action_std``: Gaussian noise on the actions (PPO's
    sampling), or, with ``seen_only``, only on the last action the policy observes (the actions
    applied stay the policy's own): whether noise helps through what it does or what it shows."""

    def __init__(self, env, policy: str, action_std: torch.Tensor | None = None, seen_only: bool = False):
        self.env, self.jit, self.obs = env, torch.jit.load(policy), env.get_observations()
        self.action_std, self.seen = action_std, None
        if seen_only and action_std is not None:
            (row,) = [r for r in env.observation_manager.layout("policy") if r["name"] == "last_action"]
            self.seen = slice(*row["slice"])

    def steps(self, n: int, each=None) -> None:
        with torch.inference_mode():
            for _ in range(n):
                obs = self.obs["policy"]
                if self.seen is not None:
                    obs = obs.clone()
                    obs[:, self.seen] += torch.randn_like(obs[:, self.seen]) * self.action_std
                action = self.jit(obs)
                if self.action_std is not None and self.seen is None:  # as in the training rollouts
                    action = action + torch.randn_like(action) * self.action_std
                self.obs, *_ = self.env.step(action)
                if each is not None:
                    each()


def probe_shift(policy: str, num_envs: int) -> None:
    env = make_env(num_envs, resampling_time_s=1000.0)  # one command for the whole probe
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    sizes = torch.tensor([0.0, 0.02, 0.05, 0.1, 0.2, 0.4])
    shift = sizes.repeat_interleave(math.ceil(num_envs / len(sizes)))[:num_envs]
    run.steps(150)
    p0 = s.ee_pos_w.clone()
    e0, r0 = (cmd.target_pos_w - p0).norm(dim=-1), quat_error_angle(s.ee_quat_w, cmd.target_quat_w)
    d = torch.randn(num_envs, 3)
    d = d / d.norm(dim=-1, keepdim=True) * shift[:, None]
    cmd.set_targets(cmd.target_pos_w + d, cmd.target_quat_w)
    run.steps(150)
    moved = s.ee_pos_w - p0
    e1, r1 = (cmd.target_pos_w - s.ee_pos_w).norm(dim=-1), quat_error_angle(s.ee_quat_w, cmd.target_quat_w)
    print(f"{policy}, {num_envs} worlds, 3 s + 3 s:")
    for v in sizes.tolist():
        m = shift == v
        along = (moved[m] * d[m]).sum(-1) / v if v > 0 else torch.zeros(int(m.sum()))
        print(f"  shift {v * 100:4.0f} cm: EE moved {moved[m].norm(dim=-1).mean() * 100:5.1f} cm, "
              f"{along.mean() * 100:5.1f} cm along the shift; error before {e0[m].mean() * 100:5.1f} cm / "
              f"{r0[m].mean().rad2deg():4.1f} deg, after {e1[m].mean() * 100:5.1f} cm / {r1[m].mean().rad2deg():4.1f} deg")


def probe_joints(policy: str, num_envs: int) -> None:
    env = make_env(num_envs, body_transform=False)
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    ws = workspace.load_workspace(workspace.default_path(env.robot.name))[0]
    ws_pos, ws_quat, ws_joints = (torch.as_tensor(ws[k]).float() for k in ("pos", "quat", "joint_pos"))
    legs = len(env.robot.leg_joint_names)
    rows = []
    # the arm's joints of 20 ms before the end stand for those at it
    held = StepBefore(lambda: (cmd.target_pos_w, cmd.target_quat_w, env.reset_base_pos_w, env.reset_base_quat_w,
                               s.joint_pos[:, legs:]))

    def record():
        idx = cmd.just_completed.nonzero().flatten()
        if len(idx):
            *pose, arm = held.at(idx)
            match(idx, *in_start_frame(*pose), arm)
        held.update()

    def match(idx, pos_b, quat_b, arm):
        # the workspace pose each target is (flat ground: the start frame is the heading frame)
        gap = (pos_b[:, None] - ws_pos).norm(dim=-1) + 1.0 - (quat_b[:, None] * ws_quat).sum(-1).abs()
        k = gap.argmin(-1)
        for j, i in enumerate(idx.tolist()):
            rows.append([cmd.last["pos_final"][i].item(), math.degrees(cmd.last["rot_final"][i].item()),
                         gap[j, k[j]].item(), *ws_joints[k[j]].tolist(), *arm[j].tolist()])

    run.steps(2 * env.max_episode_length, record)
    r = np.asarray(rows)
    pos_cm, rot_deg, need, end = r[:, 0] * 100.0, r[:, 1], r[:, 3:9], r[:, 9:15]
    arm_def = s.default_joint_pos[legs:].numpy()
    print(f"{policy}, {len(r)} commands (largest pose-match gap {r[:, 2].max():.1e}): "
          f"{pos_cm.mean():.1f} cm / {rot_deg.mean():.1f} deg")
    for j, name in enumerate(env.robot.arm_joint_names):
        travel = np.abs(need[:, j] - arm_def[j])
        off = end[:, j] - need[:, j]
        wrapped = (off + np.pi) % (2 * np.pi) - np.pi
        print(f"  {name:8s} |q_sampled - q_def| {travel.mean():.2f} rad, |q_end - q_sampled| {np.abs(off).mean():.2f} "
              f"(mod 2 pi {np.abs(wrapped).mean():.2f}); correlation of the travel with the errors "
              f"{np.corrcoef(travel, pos_cm)[0, 1]:+.2f} (position), {np.corrcoef(travel, rot_deg)[0, 1]:+.2f} (orientation)")
    rot_joints = [j for j, name in enumerate(env.robot.arm_joint_names) if name in ("SH_ROT", "FA_ROT", "WRIST_2")]
    travel = np.abs(need[:, rot_joints] - arm_def[rot_joints]).max(1)
    for lo, hi in ((0, 1), (1, 2), (2, 3), (3, 5)):
        m = (travel >= lo) & (travel < hi)
        if m.any():
            print(f"  largest rotation-joint travel in [{lo}, {hi}) rad: {m.sum()} commands, "
                  f"{pos_cm[m].mean():.1f} cm / {rot_deg[m].mean():.1f} deg")


def action_std(checkpoint: str) -> torch.Tensor:
    """The per-joint std of the actor's action distribution in an rsl_rl checkpoint."""
    actor = torch.load(checkpoint, map_location="cpu", weights_only=False)["actor_state_dict"]
    std = [v for k, v in actor.items() if k.endswith("std_param")]
    if not std:
        sys.exit(f"{checkpoint}: no std_param in the actor's state dict")
    return std[0].float()


def settling(cmd, s) -> tuple[torch.Tensor, torch.Tensor]:
    """The worlds in their command's last 0.25 s (still the same target), and for each the
    rotation from the EE to the target in the EE frame, as axis x angle (rad)."""
    idx = (cmd.time_in_command > cmd.resampling_time_s - 0.25).nonzero().flatten()
    return idx, rotvec(quat_mul(quat_conj(s.ee_quat_w[idx]), cmd.target_quat_w[idx]))


def noisy_rollout(env, policy: str, opts: dict) -> tuple[Rollout, str]:
    """The rollout of a probe with the action noise its options ask for (noise_from=<checkpoint>
    or action_std=<std>, noise_on=seen, seed=; neither std: deterministic) and its description."""
    if "noise_from" in opts and "action_std" in opts:
        sys.exit("noise_from= and action_std= both set the action noise: pass one")
    if "seed" in opts:  # after the env is built (which seeds torch and its commands' generator): other noise
        torch.manual_seed(int(opts["seed"]))
    std, how = None, "deterministic actions"
    if opts.get("noise_from"):
        std, how = action_std(opts["noise_from"]), f"actions sampled with the std of {opts['noise_from']}"
    elif float(opts.get("action_std", 0.0)) > 0:
        std = torch.full((18,), float(opts["action_std"]))
        how = f"actions sampled with std {opts['action_std']}"
    seen = opts.get("noise_on") == "seen"
    if std is not None and seen:
        how += " (on the observed last action only)"
    return Rollout(env, policy, std, seen), how


def probe_time(policy: str, num_envs: int, opts: dict) -> None:
    env = make_env(num_envs)
    run, how = noisy_rollout(env, policy, opts)
    cmd, s = env.command("ee_pose"), env.state
    t_cmd = cmd.resampling_time_s
    bins = int(round(t_cmd / 0.25))
    pos_sum, rot_sum, count = torch.zeros(bins), torch.zeros(bins), torch.zeros(bins)
    axes = []

    def record():
        b = (cmd.time_in_command / 0.25).long().clamp(0, bins - 1)
        # worlds whose command ended (or whose episode did) in this step have a new target and a
        # clock at 0 already, but errors of the old one: left out
        live = cmd.time_in_command > 0
        pos_sum.index_add_(0, b[live], cmd.pos_error[live])
        rot_sum.index_add_(0, b[live], cmd.rot_error[live])
        count.index_add_(0, b[live], torch.ones(int(live.sum())))
        idx, axis = settling(cmd, s)
        if len(idx):
            axes.append(axis)

    run.steps(2 * env.max_episode_length, record)
    print(f"{policy}, {num_envs} worlds, 2 episodes, {how}: error against the time in the command")
    for i in range(bins):
        if count[i] > 0:
            print(f"  {i * 0.25:4.2f}-{(i + 1) * 0.25:4.2f} s: {pos_sum[i] / count[i] * 100:5.1f} cm / "
                  f"{(rot_sum[i] / count[i]).rad2deg():5.1f} deg")
    v = torch.cat(axes).rad2deg()
    print(f"  in the last 0.25 s of each command ({len(v)} samples), the rotation EE -> target in the EE frame: "
          f"RMS about x / y / z {v.pow(2).mean(0).sqrt().tolist()} deg, mean |.| {v.abs().mean(0).tolist()}, "
          f"mean {v.mean(0).tolist()}")


def probe_sag(policy: str, num_envs: int, mass: float) -> None:
    import mujoco

    env = make_env(num_envs, mass=mass)
    cmd, s, sim, run = env.command("ee_pose"), env.state, env.sim, Rollout(env, policy)
    mjm, site = sim.mjm, sim.ee_site_id
    data = mujoco.MjData(mjm)
    cols = sim.joint_qpos_slice()
    arm = [i for i, name in enumerate(sim.robot.joint_names) if name in sim.robot.arm_joint_names]
    t_cmd, samples = cmd.resampling_time_s, []
    tick = [0]

    jumps, prev = [], {}

    def record():
        tick[0] += 1
        window = cmd.time_in_command > t_cmd - 0.25
        q_arm, tgt_arm = sim.qpos[:, cols][:, arm].clone(), env.action_manager.targets[:, arm].clone()
        if prev:  # step-to-step change of the targets and of the joints, both steps in the window
            both = window & prev["window"]
            jumps.append(torch.cat((tgt_arm - prev["tgt"], q_arm - prev["q"]), dim=1)[both])
        prev.update(window=window, tgt=tgt_arm, q=q_arm)
        idx = window.nonzero().flatten()  # the last bin, same target
        if tick[0] % 4 or not len(idx):
            return
        qpos = sim.qpos[idx].double().numpy()
        targets = env.action_manager.targets[idx].double().numpy()
        for k, w in enumerate(idx.tolist()):
            poses = []
            for q_arm in (qpos[k, cols][arm], targets[k, arm]):
                data.qpos[:] = qpos[k]
                data.qpos[cols.start + np.array(arm)] = q_arm
                mujoco.mj_kinematics(mjm, data)
                poses.append((data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()))
            (p_now, r_now), (p_tgt, r_tgt) = poses
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (r_tgt @ r_now.T).flatten())  # world-frame rotation now -> at targets
            samples.append((float(np.linalg.norm(p_now - s.ee_pos_w[w].double().numpy())),
                            torch.from_numpy(p_tgt - p_now).float() + s.ee_pos_w[w],
                            quat_mul(torch.from_numpy(quat).float(), s.ee_quat_w[w]),
                            s.ee_pos_w[w].clone(), s.ee_quat_w[w].clone(), cmd.target_pos_w[w].clone(),
                            cmd.target_quat_w[w].clone(), torch.from_numpy(targets[k, arm] - qpos[k, cols][arm]).float()))

    run.steps(2 * env.max_episode_length, record)
    gap = max(x[0] for x in samples)
    pos_t, quat_t, pos, quat, goal_p, goal_q, dq = (torch.stack([x[i] for x in samples]) for i in range(1, 8))
    err = lambda p, q: ((p - goal_p).norm(dim=-1) * 100, quat_error_angle(q, goal_q).rad2deg())  # noqa: E731
    (pe, oe), (pe_t, oe_t) = err(pos, quat), err(pos_t, quat_t)
    print(f"{policy}, {num_envs} worlds, 2 episodes, EE mass {mass} kg, {len(samples)} samples in the last 0.25 s "
          f"of commands (C MuJoCo's EE site vs the env's: {gap:.1e} m)")
    print(f"  EE as it is:              {pe.mean():5.2f} cm (median {pe.median():5.2f}) / {oe.mean():5.2f} deg (median {oe.median():5.2f})")
    print(f"  EE at the arm's targets:  {pe_t.mean():5.2f} cm (median {pe_t.median():5.2f}) / {oe_t.mean():5.2f} deg (median {oe_t.median():5.2f})")
    print(f"  EE at targets vs as is:   {(pos_t - pos).norm(dim=-1).mean() * 100:5.2f} cm / "
          f"{quat_error_angle(quat_t, quat).rad2deg().mean():5.2f} deg apart; better at the targets in "
          f"{(pe_t < pe).float().mean() * 100:.0f} % (position), {(oe_t < oe).float().mean() * 100:.0f} % (orientation)")
    names = [sim.robot.joint_names[i] for i in arm]
    print("  target - joint (rad), mean / RMS: " + ", ".join(
        f"{n} {m:+.3f}/{r:.3f}" for n, m, r in zip(names, dq.mean(0).tolist(), dq.pow(2).mean(0).sqrt().tolist())))
    j = torch.cat(jumps).pow(2).mean(0).sqrt()
    print("  RMS change per 20 ms step, target / joint (rad): " + ", ".join(
        f"{n} {a:.3f}/{b:.3f}" for n, a, b in zip(names, j[:len(arm)].tolist(), j[len(arm):].tolist())))


def transform_parts() -> dict[str, dict | None]:
    """The body transform one part at a time, each at the task's own range (None: all of it)."""
    task = tasks.get("pose_tracking_flat").env_cfg().commands["ee_pose"].params
    z_lo, z_hi = task["body_offset_z"]
    one = lambda **part: {**NO_BODY_OFFSET, **part}  # noqa: E731
    return {"none": one(), "xy": one(body_offset_xy=task["body_offset_xy"]), "z down": one(body_offset_z=(z_lo, 0.0)),
            "z up": one(body_offset_z=(0.0, z_hi)), "rpy": one(body_offset_rpy=task["body_offset_rpy"]), "all": None}


def window_errors(env, run: Rollout, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Window mean errors (cm, deg) of every command that completes in ``steps`` steps."""
    cmd, pos, rot = env.command("ee_pose"), [], []

    def record():
        done = cmd.just_completed
        pos.append(cmd.last["pos_window"][done] * 100)
        rot.append(cmd.last["rot_window"][done].rad2deg())

    run.steps(steps, record)
    return torch.cat(pos), torch.cat(rot)


def probe_transform(policy: str, num_envs: int) -> None:
    print(f"{policy}, {num_envs} worlds x 2 episodes per row: window errors by the part of the body transform")
    for name, part in transform_parts().items():
        torch.manual_seed(0)
        env = make_env(num_envs, body_offset=part)
        pe, oe = window_errors(env, Rollout(env, policy), 2 * env.max_episode_length)
        print(f"  {name:7s} {len(pe):4d} commands: {pe.mean():5.2f} cm (median {pe.median():5.2f}) / "
              f"{oe.mean():5.2f} deg (median {oe.median():5.2f})")


def probe_gains(policy: str, num_envs: int) -> None:
    env = make_env(num_envs, body_transform=False)
    run = Rollout(env, policy)
    run.steps(170)  # 3.4 s: settled, inside the first command's reward window
    layout = {row["name"]: slice(*row["slice"]) for row in env.observation_manager.layout("policy")}
    jit = torch.jit.load(policy)
    jac = torch.autograd.functional.jacobian(lambda o: jit(o).sum(0), run.obs["policy"].clone()).mean(1)
    arm = [i for i, n in enumerate(env.robot.joint_names) if n in env.robot.arm_joint_names]
    q, a, kp = (layout[k] for k in ("joint_pos", "last_action", "keypoint_error"))
    print(f"{policy}, {num_envs} worlds, 3.4 s into a command without body transform: the mean Jacobian")
    for i in arm:
        print(f"  {env.robot.joint_names[i]:8s} d a / d q {jac[i, q.start + i]:+5.2f}   d a / d a_prev "
              f"{jac[i, a.start + i]:+5.2f}   |d a / d keypoint error| {jac[i, kp].norm():5.2f} per m")


def probe_integral(policy: str, num_envs: int) -> None:
    print(f"{policy}, {num_envs} worlds, one command, 2 s to settle, then the outer loop for 6 s:")

    for k in (0.0, 0.02, 0.05):
        torch.manual_seed(0)
        env = make_env(num_envs, resampling_time_s=1000.0)
        cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
        run.steps(100)
        goal_p, goal_q = cmd.target_pos_w.clone(), cmd.target_quat_w.clone()
        virt_p, virt_q = goal_p.clone(), goal_q.clone()
        rows = []
        # the policy sees each virtual target a step late (the observation came before it); a
        # world that falls and resets keeps its old goal here: a probe, not a controller
        for t in range(300):
            if k > 0:
                virt_p += k * (goal_p - s.ee_pos_w)
                turn = quat_from_rotvec(k * rotvec(quat_mul(goal_q, quat_conj(s.ee_quat_w))))
                virt_q = normalize(quat_mul(turn, virt_q))
                cmd.set_targets(virt_p, virt_q)
            run.steps(1)
            if t % 100 == 99:
                pe = (goal_p - s.ee_pos_w).norm(dim=-1) * 100
                oe = quat_error_angle(s.ee_quat_w, goal_q).rad2deg()
                rows.append(f"{(t + 1) * 0.02:.0f} s {pe.mean():5.2f} cm (median {pe.median():5.2f}) / {oe.mean():5.2f} "
                            f"deg (median {oe.median():5.2f}), virtual target {(virt_p - goal_p).norm(dim=-1).mean() * 100:5.1f} cm off")
        print(f"  k={k:<5g}" + "; ".join(rows))


def probe_tail(policy: str, num_envs: int, mass: float = 1.0, arm_start: float | None = None) -> None:
    env = make_env(num_envs, mass=mass, arm_start=arm_start)
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    rows, start = [], torch.zeros(num_envs, 2)

    def note_start(mask):  # the EE's distance and angle from targets drawn in this step
        start[mask, 0] = (cmd.target_pos_w - s.ee_pos_w)[mask].norm(dim=-1)
        start[mask, 1] = quat_error_angle(s.ee_quat_w, cmd.target_quat_w)[mask].rad2deg()

    note_start(torch.ones(num_envs, dtype=torch.bool))
    held = StepBefore(lambda: (cmd.target_pos_w, cmd.target_quat_w, env.reset_base_pos_w, env.reset_base_quat_w,
                               start, cmd.episode_commands, cmd.time_in_command))

    def rows_of(idx, pos_err, rot_err, fell):
        *pose, st, k, t = held.at(idx)
        pos_b, quat_b = in_start_frame(*pose)
        turn = quat_error_angle(quat_b, cmd.fallback_quat_b.expand_as(quat_b)).rad2deg()
        rows.append(torch.stack((pos_err, rot_err, pos_b[:, :2].norm(dim=-1), pos_b[:, 2], turn, st[:, 0] * 100,
                                 st[:, 1], k, torch.full_like(k, float(fell)), t + env.step_dt), 1))

    def record():
        # a fall (a termination, diverged worlds included) takes the command in progress, even one
        # that completed in the same step: it counts in the falls, with no errors
        fell = env.extras["terminated"]
        idx = (cmd.just_completed & ~fell).nonzero().flatten()
        if len(idx):
            rows_of(idx, cmd.last["pos_window"][idx] * 100, cmd.last["rot_window"][idx].rad2deg(), False)
        idx = fell.nonzero().flatten()
        if len(idx):
            rows_of(idx, torch.full((len(idx),), math.nan), torch.full((len(idx),), math.nan), True)
        note_start(cmd.time_in_command < 0.5 * env.step_dt)
        held.update()

    run.steps(2 * env.max_episode_length, record)
    r = torch.cat(rows)
    fell = r[:, 8] > 0
    bad = ~fell & ~r[:, :2].isfinite().all(1)
    r, fell = r[~bad], fell[~bad]
    pe, oe = r[~fell, 0], r[~fell, 1]
    worst = torch.zeros_like(fell)
    worst[~fell] = pe >= pe.quantile(0.9)
    t_fall, window_opens = r[fell, 9], cmd.resampling_time_s - cmd.reward_window_s
    print(f"{policy}, {num_envs} worlds x 2 episodes, EE mass {mass} kg"
          + (f", arm starts from the workspace in {arm_start:g} of the resets" if arm_start else "")
          + f", {len(pe)} commands completed"
          + (f" ({int(bad.sum())} with non-finite errors left out)" if bad.any() else "")
          + f": {pe.mean():.2f} cm (median {pe.median():.2f}) / {oe.mean():.2f} deg (median {oe.median():.2f}); the worst "
          f"10 % by position hold {pe[worst[~fell]].sum() / pe.sum() * 100:.0f} % of the position sum, "
          f"{oe[worst[~fell]].sum() / oe.sum() * 100:.0f} % of the orientation sum; {int(fell.sum())} commands ended in a fall"
          + (f", {t_fall.mean():.2f} s into them on average, {int((t_fall < window_opens).sum())} before the reward "
             f"window opens at {window_opens:g} s" if fell.any() else ""))
    names = ("target xy distance (m)", "target height (m)", "target turn from q_def's EE (deg)",
             "EE's distance at the draw (cm)", "EE's angle at the draw (deg)")
    bins = [(name, r[:, j], r[:, j].quantile(torch.tensor([0.25, 0.5, 0.75])), "quartile") for j, name in enumerate(names, start=2)]
    bins.append(("the command's place in the episode (commands before it)", r[:, 7], torch.tensor([0.5, 1.5]), "value"))
    for name, x, inner, how in bins:
        cell = torch.bucketize(x.contiguous(), inner, right=True)  # a bin index per row: ties land in one bin
        cells = []
        for c in range(len(inner) + 1):
            m = cell == c
            done = m & ~fell
            if done.any():
                label = f"[{x[m].min():.2f}, {x[m].max():.2f}]" if how == "quartile" else f"{c}"
                cells.append(f"{label} {r[done, 0].mean():5.2f} cm / {r[done, 1].mean():5.2f} deg, {int((m & fell).sum())} falls")
        print(f"  {name}: worst 10 % {x[worst].mean():.2f}, the rest {x[~worst & ~fell].mean():.2f}"
              + (f", falls {x[fell].mean():.2f}" if fell.any() else "") + f"; by {how}: " + "; ".join(cells))


def at_range_end(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Joints within 0.05 rad of either end of their range."""
    return torch.minimum(q - lower, upper - q) < 0.05


def probe_far(policy: str, num_envs: int, episodes: int, threshold_cm: float, mass: float) -> None:
    """The commands that end far off (window position error over ``threshold_cm``) against the
    rest, from the state the step before each command completed: the base's height against its
    start and its tilt, arm joints within 0.05 rad of a range end, and the target in the start
    frame, and whether the arm touches the trunk or a leg. Whether the mean's tail is the body
    (a stumble, a crouch), the arm held by the body or at an end stop, or where the targets are."""
    env = make_env(num_envs, mass=mass)
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    legs = len(env.robot.leg_joint_names)
    names = env.robot.joint_names[legs:]
    # the arm's contacts with the trunk and legs (collision bits 8 against 2 and 4, robots/alma/alma.xml)
    contype = torch.as_tensor(env.sim.mjm.geom_contype)
    arm_geom, body_geom = (contype & 8) > 0, (contype & 6) > 0
    touching = torch.zeros(num_envs)

    def touch_now() -> torch.Tensor:
        d = env.sim.data
        n = int(d.nacon.numpy()[0])
        g = wp.to_torch(d.contact.geom)[:n].long().cpu()
        world = wp.to_torch(d.contact.worldid)[:n].long().cpu()
        active = wp.to_torch(d.contact.dist)[:n].cpu() <= 0.0
        ok = (g >= 0).all(1)
        g = g.clamp_min(0)
        pair = ok & active & ((arm_geom[g[:, 0]] & body_geom[g[:, 1]]) | (arm_geom[g[:, 1]] & body_geom[g[:, 0]]))
        out = torch.zeros(num_envs)
        out[world[pair]] = 1.0
        return out

    held = StepBefore(lambda: (cmd.target_pos_w, cmd.target_quat_w, env.reset_base_pos_w, env.reset_base_quat_w,
                               s.base_pos_w, s.base_quat_w, s.joint_pos, touching))
    rows = []

    def record():
        idx = (cmd.just_completed & ~env.extras["terminated"]).nonzero().flatten()
        if len(idx):
            t_pos, t_quat, b0_pos, b0_quat, b_pos, b_quat, q, touch = held.at(idx)
            pos_b, _ = in_start_frame(t_pos, t_quat, b0_pos, b0_quat)
            near = at_range_end(q[:, legs:], s.joint_lower[legs:], s.joint_upper[legs:])
            tilt = tilt_deg(b_quat)
            rows.append(torch.cat((cmd.last["pos_window"][idx, None] * 100, cmd.last["rot_window"][idx, None].rad2deg(),
                                   (b_pos[:, 2] - b0_pos[:, 2])[:, None] * 100, tilt[:, None],
                                   pos_b[:, :2].norm(dim=-1, keepdim=True), pos_b[:, 2:3], touch[:, None],
                                   near.float()), 1))
        touching.copy_(touch_now())
        held.update()

    run.steps(episodes * env.max_episode_length, record)
    r = torch.cat(rows)
    pe = r[:, 0]
    far = pe > threshold_cm
    print(f"{policy}, {num_envs} worlds x {episodes} episodes, EE mass {mass} kg: {len(r)} commands completed, "
          f"{pe.mean():.2f} cm (median {pe.median():.2f}); {int(far.sum())} over {threshold_cm:g} cm hold "
          f"{pe[far].sum() / pe.sum() * 100:.0f} % of the position sum (the rest average {pe[~far].mean():.2f} cm)")
    if not far.any():
        return
    cols = (("orientation error (deg)", 1), ("base height against its start (cm)", 2), ("base tilt (deg)", 3),
            ("target xy distance from the start frame (m)", 4), ("target height in the start frame (m)", 5),
            ("share with the arm touching the trunk or a leg", 6))
    for label, j in cols:
        print(f"  {label}: far {r[far, j].mean():.2f} (median {r[far, j].median():.2f}), "
              f"the rest {r[~far, j].mean():.2f} (median {r[~far, j].median():.2f})")
    cells = ", ".join(f"{n} {r[far, 7 + k].mean() * 100:.0f} / {r[~far, 7 + k].mean() * 100:.0f} %" for k, n in enumerate(names))
    print(f"  arm joints within 0.05 rad of a range end (far / the rest): {cells}")
    any_near = r[:, 7:].amax(1) > 0
    print(f"  any arm joint there: far {any_near[far].float().mean() * 100:.0f} %, the rest "
          f"{any_near[~far].float().mean() * 100:.0f} %")


FALL_FEATURES = ("base tilt (deg)", "tip toward the EE (cos)", "base height against its start (cm)",
                 "feet in contact", "fastest arm joint (rad/s)", "shoulder/elbow torque / limit",
                 "leg torque / limit", "EE reach from the base, horizontal (m)", "EE height against the base's start (m)",
                 "base angular speed (rad/s)")


def probe_falls(policy: str, num_envs: int, episodes: int, mass: float, before_s: float) -> None:
    """How the robot falls: for every episode that ends in a fall (a base or knee contact), the
    state over the ``before_s`` seconds before it (FALL_FEATURES: whether the base tips toward
    the arm, feet lift, the arm swings fast, drives saturate), against the episodes that did not
    fall at the same time into their command; which termination ended it, and when in its
    command."""
    env = make_env(num_envs, mass=mass)
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    legs = len(env.robot.leg_joint_names)
    limit = torch.tensor(env.robot.effort_limit)
    horizon = max(1, int(round(before_s / env.step_dt)))
    ring = torch.zeros(horizon, num_envs, len(FALL_FEATURES))
    stamp = torch.zeros(horizon, num_envs)  # the time into its command of each ring entry
    steps = [0]
    falls, causes, when, alive = [], [], [], []

    def features() -> torch.Tensor:
        up = quat_apply(s.base_quat_w, torch.tensor([0.0, 0.0, 1.0]).expand(num_envs, 3))
        reach = (s.ee_pos_w - s.base_pos_w)[:, :2]
        tip = (normalize(up[:, :2]) * normalize(reach)).sum(-1)
        feet = (s.foot_forces_w.norm(dim=-1) > 1.0).float().sum(-1)
        ratio = s.joint_torque.abs() / limit
        return torch.stack((tilt_deg(s.base_quat_w), tip, (s.base_pos_w[:, 2] - env.reset_base_pos_w[:, 2]) * 100, feet,
                            s.joint_vel[:, legs:].abs().amax(-1), ratio[:, legs:legs + 3].amax(-1),
                            ratio[:, :legs].amax(-1), reach.norm(dim=-1), s.ee_pos_w[:, 2] - env.reset_base_pos_w[:, 2],
                            s.base_ang_vel_b.norm(dim=-1)), -1)

    def record():
        k = steps[0]
        fell = env.extras["terminated"] & ~env.termination_manager.time_outs
        if k >= horizon and fell.any():
            order = [(k - horizon + j) % horizon for j in range(horizon)]  # oldest first
            idx = fell.nonzero().flatten()
            falls.append(ring[order][:, idx].permute(1, 0, 2))
            when.append(stamp[(k - 1) % horizon][idx])
            causes.extend([n for n, d in env.termination_manager.term_dones.items() if d[i]] for i in idx.tolist())
        ring[k % horizon] = features()
        stamp[k % horizon] = cmd.time_in_command
        if k >= horizon:
            alive.append(ring[(k - 1) % horizon][~fell])  # the step before, as a fall's last entry
        steps[0] += 1

    with torch.inference_mode():
        run.steps(episodes * env.max_episode_length, record)
    episodes_run = num_envs * episodes
    if not falls:
        print(f"{policy}, EE mass {mass} kg: no falls in about {episodes_run} episodes")
        return
    f = torch.cat(falls)  # (falls, horizon, features)
    rest = torch.cat(alive)
    t = torch.cat(when)
    names = sorted({n for c in causes for n in c})
    print(f"{policy}, {num_envs} worlds x {episodes} episodes, EE mass {mass} kg: {len(f)} falls "
          f"({', '.join(f'{n} {sum(n in c for c in causes)}' for n in names)}), {t.mean():.2f} s into their "
          f"command on average ({int((t < 1.0).sum())} within its first second)")
    marks = [j for j in (0, horizon // 2, horizon - horizon // 5, horizon - 1)]
    head = "  ".join(f"{(j - horizon + 1) * env.step_dt:+.2f} s" for j in marks)
    print(f"  {'':40s} {head}   the rest (median)")
    for c, name in enumerate(FALL_FEATURES):
        cells = "  ".join(f"{f[:, j, c].median():7.2f}" for j in marks)
        print(f"  {name:40s} {cells}   {rest[:, c].median():7.2f}")


def probe_stuck(policy: str, num_envs: int, opts: dict) -> None:
    """In the last 0.25 s of each command (actions as in probe_time), the samples
    with a large rotation error about one EE axis against the rest: how often each arm joint
    sits within 0.05 rad of its range's end, its PD target lies beyond it, or its torque is
    within 5 % of the drive's limit. Whether a stuck error is a joint at a limit or a saturated drive."""
    env = make_env(num_envs, seed=int(opts["env_seed"]) if "env_seed" in opts else None)
    run, how = noisy_rollout(env, policy, opts)
    cmd, s = env.command("ee_pose"), env.state
    legs = 12
    lower, upper = s.joint_lower[legs:], s.joint_upper[legs:]
    effort = torch.as_tensor(env.robot.effort_limit[legs:], dtype=torch.float32)
    rows = []

    def record():
        idx, axis = settling(cmd, s)
        if len(idx):
            axis = axis.rad2deg()
            q, q_star = s.joint_pos[idx, legs:], env.action_manager.targets[idx, legs:]
            at_limit = at_range_end(q, lower, upper)
            beyond = (q_star > upper) | (q_star < lower)
            saturated = s.joint_torque[idx, legs:].abs() > 0.95 * effort
            rows.append(torch.cat((axis.abs(), at_limit.float(), beyond.float(), saturated.float(),
                                   cmd.pos_error[idx, None] * 100.0, cmd.rot_error[idx, None].rad2deg()), -1))

    run.steps(2 * env.max_episode_length, record)
    r = torch.cat(rows)
    names = env.robot.joint_names[legs:]
    arm = len(names)  # the columns: 3 axes, then arm-wide blocks of at_limit, beyond, saturated, then pos, rot
    pos, rot = r[:, 3 + 3 * arm], r[:, 4 + 3 * arm]
    print(f"{policy}, {num_envs} worlds, 2 episodes, {how}: {len(r)} samples of the last 0.25 s, "
          f"position mean {pos.mean():.2f} cm, orientation mean {rot.mean():.2f} deg")
    groups = [(f"|rotation about EE {axis}| > 20 deg", r[:, a] > 20.0) for a, axis in enumerate("xyz")]
    groups.append(("position error > 10 cm", pos > 10.0))
    for label, big in groups:
        if not big.any():
            continue
        print(f"  {label}: {int(big.sum())} samples ({big.float().mean() * 100:.1f} %), "
              f"{pos[big].sum() / pos.sum() * 100:.0f} % of the position error sum, "
              f"{rot[big].sum() / rot.sum() * 100:.0f} % of the orientation error sum")
        blocks = ("within 0.05 rad of a limit", "target beyond its range", "torque at 95 % of peak")
        for what, col in zip(blocks, range(3, 3 + 3 * arm, arm)):
            cells = ", ".join(f"{n} {r[big, col + j].mean() * 100:.0f} / {r[~big, col + j].mean() * 100:.0f} %"
                              for j, n in enumerate(names))
            print(f"    {what} (these / the rest): {cells}")


def probe_drift(policy: str, num_envs: int, commands: int, mass: float, disturb: bool) -> None:
    env = make_env(num_envs, mass=mass, episode_s=commands * 4.0, disturb=disturb)
    cmd, s, run = env.command("ee_pose"), env.state, Rollout(env, policy)
    sites, foot_ids = env.sim.view("site_xpos"), torch.tensor(env.sim.foot_site_ids)
    feet_start = sites[:, foot_ids].clone()
    legs = 12

    def stance() -> torch.Tensor:  # (N, 5): mean and largest foot shift (cm), base shift and drop (cm), leg joints (rad)
        shift = (sites[:, foot_ids, :2] - feet_start[..., :2]).norm(dim=-1) * 100
        base = (s.base_pos_w - env.reset_base_pos_w) * 100
        joints = (s.joint_pos - env.reset_joint_pos)[:, :legs].abs().mean(-1)
        return torch.stack((shift.mean(-1), shift.amax(-1), base[:, :2].norm(dim=-1), -base[:, 2], joints), -1)

    held = StepBefore(lambda: (stance(), cmd.episode_commands))
    rows = []  # place, fell, position (cm), orientation (deg), the stance's five

    def record():
        fell = env.extras["terminated"]
        done = cmd.just_completed & ~fell
        st, k = held.values
        for idx, f in ((done.nonzero().flatten(), False), (fell.nonzero().flatten(), True)):
            if len(idx):
                err = (torch.full((len(idx), 2), math.nan) if f else
                       torch.stack((cmd.last["pos_window"][idx] * 100, cmd.last["rot_window"][idx].rad2deg()), -1))
                rows.append(torch.cat((k[idx, None] + 1, torch.full((len(idx), 1), float(f)), err, st[idx]), -1))
        reset = env.episode_length_buf == 0  # worlds reset in this step (falls, time-outs): their new start
        feet_start[reset] = sites[:, foot_ids][reset]
        held.update()

    run.steps(env.max_episode_length, record)
    r = torch.cat(rows)
    print(f"{policy}, {num_envs} worlds x one episode of {commands} commands ({commands * 4:g} s), "
          + ("pushes, EE impulses and the task's payloads" if disturb else f"EE mass {mass} kg, no pushes or impulses")
          + f": {int((r[:, 1] == 0).sum())} commands completed, {int(r[:, 1].sum())} falls")
    print("  place  done  falls   mean / median cm  over 10 cm   deg   | at the end (or the fall): feet shift mean / max (cm), "
          "base shift (cm), base drop (cm), leg joints from reset (rad)")
    for place in range(1, commands + 1):
        m = r[:, 0] == place
        ok, fl = m & (r[:, 1] == 0), m & (r[:, 1] > 0)
        if not m.any():
            continue
        pe = r[ok, 2]
        errs = (f"{pe.mean():6.2f} / {pe.median():5.2f}   {(pe > 10).float().mean() * 100:5.1f} %  {r[ok, 3].mean():6.2f}"
                if ok.any() else " " * 36)
        stance_ok = " / ".join(f"{v:.2f}" for v in r[ok, 4:].mean(0).tolist()) if ok.any() else "-"
        stance_fl = (" | falls " + " / ".join(f"{v:.2f}" for v in r[fl, 4:].mean(0).tolist())) if fl.any() else ""
        print(f"  {place:5d} {int(ok.sum()):5d} {int(fl.sum()):6d}   {errs}   | {stance_ok}{stance_fl}")


def probe_speeds(policy: str, num_envs: int, std: float) -> None:
    """The largest speeds of training-like rollouts (the rough mix with its pushes, EE impulses
    and curriculum levels, Gaussian action noise of ``std``), one episode: what the
    unstable-world bounds (SimCfg.max_speed, max_base_speed) must stay clear of."""
    cfg = tasks.get("pose_tracking").env_cfg()
    cfg.scene.num_envs, cfg.device = num_envs, "cpu"
    env = ManagerBasedRLEnv(cfg)
    run = Rollout(env, policy, action_std=torch.full((18,), std))
    qvel, peaks = env.sim.qvel, []

    def record():
        v = qvel.abs()
        peaks.append(torch.stack((qvel[:, :3].norm(dim=-1), v[:, 3:6].amax(-1), v[:, 6:].amax(-1)), -1))

    torch.manual_seed(0)
    run.steps(env.max_episode_length, record)
    p = torch.stack(peaks)
    print(f"{num_envs} worlds x {len(peaks)} steps, action noise std {std:g}, "
          f"{int(env.unstable_count)} unstable")
    for j, name in enumerate(("base speed (m/s)", "base angular, largest axis (rad/s)", "joints, largest (rad/s)")):
        x = p[..., j].flatten()
        print(f"  {name}: median {x.median():.2f}, p99.9 {x.quantile(0.999):.2f}, max {x.max():.2f}")


PROBES = ("shift", "joints", "time", "sag", "transform", "gains", "integral", "tail", "far", "falls", "stuck", "speeds",
          "drift")
OPTIONS = {"policy": str, "num_envs": int, "mass": float, "episodes": int, "threshold": float, "arm_start": float,
           "commands": int, "disturb": str, "action_std": float, "noise_from": str, "noise_on": str, "seed": int,
           "env_seed": int, "before": float}
"""Every probe's options and their types; the probes read them as the strings they were given."""


def main(argv: list[str]) -> int:
    from wbpose.cli import parse_overrides
    from wbpose.errors import ConfigError, closest
    from wbpose.export import check_policy_path

    if not argv or argv[0] not in PROBES:
        raise ConfigError(f"give a probe, one of {'|'.join(PROBES)} (--help: what each does)")
    mode = argv[0]
    opts = {k: str(v) for k, v in parse_overrides(argv[1:]).items()}
    for key, value in opts.items():
        if key not in OPTIONS:
            raise ConfigError(f"unknown option {key!r}{closest(key, sorted(OPTIONS))} (options: {', '.join(OPTIONS)})")
        try:
            OPTIONS[key](value)
        except ValueError:
            raise ConfigError(f"{key}: expected {OPTIONS[key].__name__}, got {value!r}") from None
    policy = str(check_policy_path(opts.get("policy", "policies/pose_tracking_alma.pt")))
    if "noise_from" in opts and not Path(opts["noise_from"]).is_file():
        raise ConfigError(f"noise_from: checkpoint not found: {opts['noise_from']}")
    if mode == "shift":
        probe_shift(policy, int(opts.get("num_envs", 96)))
    elif mode == "joints":
        probe_joints(policy, int(opts.get("num_envs", 64)))
    elif mode == "time":
        probe_time(policy, int(opts.get("num_envs", 64)), opts)
    elif mode == "sag":
        probe_sag(policy, int(opts.get("num_envs", 64)), float(opts.get("mass", 1.0)))
    elif mode == "transform":
        probe_transform(policy, int(opts.get("num_envs", 64)))
    elif mode == "gains":
        probe_gains(policy, int(opts.get("num_envs", 32)))
    elif mode == "integral":
        probe_integral(policy, int(opts.get("num_envs", 96)))
    elif mode == "far":
        probe_far(policy, int(opts.get("num_envs", 64)), int(opts.get("episodes", 2)),
                  float(opts.get("threshold", 10.0)), float(opts.get("mass", 1.0)))
    elif mode == "tail":
        probe_tail(policy, int(opts.get("num_envs", 64)), float(opts.get("mass", 1.0)),
                   float(opts["arm_start"]) if "arm_start" in opts else None)
    elif mode == "falls":
        probe_falls(policy, int(opts.get("num_envs", 64)), int(opts.get("episodes", 2)),
                    float(opts.get("mass", 1.0)), float(opts.get("before", 1.0)))
    elif mode == "stuck":
        probe_stuck(policy, int(opts.get("num_envs", 64)), opts)
    elif mode == "drift":
        probe_drift(policy, int(opts.get("num_envs", 64)), int(opts.get("commands", 6)),
                    float(opts.get("mass", 1.0)), opts.get("disturb", "0").lower() not in ("0", "false"))
    elif mode == "speeds":
        probe_speeds(policy, int(opts.get("num_envs", 48)), float(opts.get("action_std", 0.22)))
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
