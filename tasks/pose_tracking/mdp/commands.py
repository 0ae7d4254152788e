"""The keypoint pose command: where the end-effector must go, and how far it is.

A target is an EE pose drawn from the pre-sampled arm workspace (cylinder bins), moved by a
random body transform (poses that need the body, not only the arm), and fixed in the world
relative to the heading frame of the base at the episode's start. The pose is represented by
three vertices of a cube centred on the EE (Portela et al. 2025): their target-minus-current
differences in the base frame are the observed command, their distances drive the rewards.

Everything rewards, observations, curricula and play read is computed once per step here.

``representation`` picks the observed command for the paper's representation study (its Sec.
V-A): ``keypoints`` (the default, the three keypoints' differences, 9 values) or the EE position
difference with (A) ``quaternion`` (the orientation difference q_cmd * conj(q_ee), both in the
base frame, w >= 0: 7 values), (B) ``euler`` (XYZ Euler angles of the command minus those of the
EE, base frame, not wrapped: 6) or (C) ``rot6d`` (the first two columns of the rotation matrices,
command minus EE, base frame: 9). With the last three the rewards are the paper's separate-error
forms (``pose_tracking``: exp(-(|dp| + angle) / std) in the window; ``pose_progress``: the gain in
both errors, paid only when both fall below their best of the command), and
``adapt_config`` puts those terms in place of the keypoint ones.

An integral term (``integral_gain`` > 0; off in training) moves the *observed* targets, never the
measured ones: from ``integral_start_s`` into a command, each keypoint within
``integral_max_error`` of its target accumulates ``integral_gain`` x its error per second into an
offset (at most ``integral_limit`` long) that the observation adds to its target-minus-current
difference. A policy that settles short of a target (a proportional loop's offset: the arm's sag
under gravity and payload) is thereby asked for a little more until the real error is gone;
keypoints far off (another arm configuration, an end stop) do not wind it up. The offsets start
from zero with every command.

Hard-command replay (``replay_probability`` > 0; training only, off by default): the targets of
commands whose window position error ended above ``replay_min_error`` go into a ring buffer of
``replay_buffer_size`` poses, kept in the heading frame of their episode's start; a resample then
takes one of them (uniformly) with that probability instead of a fresh draw, placed in the new
episode's heading frame and checked against the ground as a fresh one is. The far-off commands,
near and low targets where the arm ends in another configuration, are then met more often than
the sampler draws them. The buffer is not
kept in checkpoints: a resumed run fills it again.

Distant targets (``far_probability`` > 0; training only, off by default): a resample then draws
``far_candidates`` targets that clear the ground and keeps the one farthest from where the EE is,
so that moves between distant poses, where the arm jams on the body, come more often than the
sampler's uniform draw gives them. Without it, the stream of targets is the same as before.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Annotated, ClassVar

import mujoco
import torch
import warp as wp

from wbpose.config import COUNT, FINITE, NON_NEGATIVE, ORDERED, POSITIVE, UNIT
from wbpose.managers.base import masked_mean, masked_median
from wbpose.managers.command import CommandTerm
from wbpose.tasks.pose_tracking.mdp import kernels
from wbpose.utils.math import (
    euler_xyz,
    quat_apply,
    quat_apply_inverse,
    quat_conj,
    quat_error_angle,
    quat_mul,
    rotation_6d,
    transform_points,
    yaw_quat,
)


def cube_keypoints(size: float) -> torch.Tensor:
    """Three non-collinear vertices of a cube of side ``size`` centred on the EE, EE frame."""
    h = size / 2.0
    return torch.tensor([[h, h, h], [-h, h, h], [h, -h, h]])


REPRESENTATIONS = {"keypoints": 9, "quaternion": 7, "euler": 6, "rot6d": 9}
"""The observed command's representations and their widths."""


def rotation_difference(representation: str, q_cmd: torch.Tensor, q_ee: torch.Tensor) -> torch.Tensor:
    """The observed orientation difference of the separate-error representations, from the
    commanded and current orientations (both in the base frame): ``quaternion`` q_cmd * conj(q_ee)
    with w >= 0 (4), ``euler`` the XYZ angles' difference (3), ``rot6d`` the 6D vectors' (6)."""
    if representation == "quaternion":
        dq = quat_mul(q_cmd, quat_conj(q_ee))
        return dq * torch.where(dq[..., :1] < 0.0, -1.0, 1.0)  # one of the double cover: w >= 0
    if representation == "euler":
        return euler_xyz(q_cmd) - euler_xyz(q_ee)
    if representation == "rot6d":
        return rotation_6d(q_cmd) - rotation_6d(q_ee)
    raise ValueError(f"no rotation difference for representation {representation!r}")


class KeypointPoseCommand(CommandTerm):
    INTEGRATOR_PARAMS: ClassVar[dict[str, str]] = {
        "gain": "integral_gain", "start_s": "integral_start_s", "limit_m": "integral_limit",
        "max_error_m": "integral_max_error"}
    """The integral term's settings as policy.json's ``command.integrator`` names them, and the
    constructor parameters (and attributes) that hold them."""
    INTEGRATOR_RULE = ("per control step, from start_s into each command: for each keypoint k with "
                       "|p_target_k - p_current_k| < max_error_m, offset_k += gain * control_dt * "
                       "(p_target_k - p_current_k), then |offset_k| held at limit_m at most (world frame); "
                       "the observed command uses p_target_k + offset_k; offsets start at 0 with each "
                       "command; gain 0: off")

    def __init__(
        self,
        env,
        resampling_time_s: Annotated[float, POSITIVE] = 4.0,
        reward_window_s: Annotated[float, POSITIVE] = 2.0,
        cube_size: Annotated[float, POSITIVE] = 0.3,
        workspace_file: str = "workspace_alma.npz",
        workspace_size: Annotated[int, COUNT] = 10000,
        num_bins: Annotated[int, COUNT] = 5,
        body_offset_xy: Annotated[float, NON_NEGATIVE] = 0.2,
        body_offset_z: Annotated[tuple[float, float], ORDERED] = (-0.3, 0.1),
        body_offset_rpy: Annotated[float, NON_NEGATIVE] = math.pi / 6,
        min_height: Annotated[float, FINITE] = 0.08,
        max_tries: Annotated[int, COUNT] = 8,
        integral_gain: Annotated[float, NON_NEGATIVE] = 0.0,
        integral_start_s: Annotated[float, NON_NEGATIVE] = 1.0,
        integral_limit: Annotated[float, POSITIVE] = 0.05,
        integral_max_error: Annotated[float, POSITIVE] = 0.05,
        replay_probability: Annotated[float, UNIT] = 0.0,
        replay_min_error: Annotated[float, POSITIVE] = 0.05,
        replay_buffer_size: Annotated[int, COUNT] = 4096,
        representation: str = "keypoints",
        far_probability: Annotated[float, UNIT] = 0.0,
        far_candidates: Annotated[int, COUNT] = 4,
    ):
        from wbpose.tasks.pose_tracking.workspace import WorkspaceSampler, load_or_generate, resolve_path

        if min(integral_gain, integral_start_s) < 0.0 or min(integral_limit, integral_max_error) <= 0.0:
            raise ValueError(f"the command's integral term needs integral_gain >= 0, integral_start_s >= 0 and "
                             f"integral_limit, integral_max_error > 0 (got {integral_gain}, {integral_start_s}, "
                             f"{integral_limit}, {integral_max_error})")

        if not 0.0 <= replay_probability <= 1.0 or replay_min_error <= 0.0 or int(replay_buffer_size) < 1:
            raise ValueError(f"the command's hard-command replay needs 0 <= replay_probability <= 1, "
                             f"replay_min_error > 0 and replay_buffer_size >= 1 (got {replay_probability}, "
                             f"{replay_min_error}, {replay_buffer_size})")

        if representation not in REPRESENTATIONS:
            raise ValueError(f"unknown command representation {representation!r}; choose from "
                             f"{', '.join(REPRESENTATIONS)}")
        if representation != "keypoints" and integral_gain > 0.0:
            raise ValueError("the command's integral term moves observed keypoints: it needs representation=keypoints")
        super().__init__(env)
        n, dev = env.num_envs, env.device
        self.representation = representation
        self.resampling_time_s = resampling_time_s
        self.reward_window_s = reward_window_s
        self.body_offset_xy = body_offset_xy
        self.body_offset_z = tuple(body_offset_z)
        self.body_offset_rpy = body_offset_rpy
        self.min_height = min_height
        self.max_tries = max(1, int(max_tries))
        ws = load_or_generate(resolve_path(workspace_file), env.sim.mjm, env.robot, num_poses=workspace_size)
        self.sampler = WorkspaceSampler(torch.as_tensor(ws["pos"]), torch.as_tensor(ws["quat"]),
                                        num_bins=num_bins, device=dev)
        self.keypoints_ee = cube_keypoints(cube_size).to(dev)
        xy, (z0, z1), a = body_offset_xy, self.body_offset_z, body_offset_rpy
        self._offset_lo = torch.tensor([-xy, -xy, z0, -a, -a, -a], device=dev)
        self._offset_span = torch.tensor([xy, xy, z1, a, a, a], device=dev) - self._offset_lo
        self.fallback_pos_b, self.fallback_quat_b = self._default_ee_pose(env)
        self._fallback_host = (self.fallback_pos_b.tolist(), self.fallback_quat_b.tolist())  # kernel constants

        z3 = lambda: torch.zeros(n, 3, device=dev)  # noqa: E731
        self.target_pos_w, self.target_quat_w = z3(), torch.zeros(n, 4, device=dev)
        self.target_quat_w[:, 0] = 1.0
        self.target_keypoints_w = torch.zeros(n, 3, 3, device=dev)
        self.keypoints_w = torch.zeros(n, 3, 3, device=dev)
        self.keypoint_dist = torch.zeros(n, 3, device=dev)
        self.best_dist = torch.zeros(n, 3, device=dev)
        self.progress = torch.zeros(n, device=dev)
        self.time_in_command = torch.zeros(n, device=dev)
        self.in_window = torch.zeros(n, dtype=torch.bool, device=dev)
        self.just_completed = torch.zeros(n, dtype=torch.bool, device=dev)
        """Commands that completed in the last step (their figures are in ``last``)."""
        self.command_index = torch.zeros(n, dtype=torch.long, device=dev)
        """How many commands each world has drawn before its current one: the position of its
        targets in its own random stream, whatever the policy did (falls included). A command
        that has just completed is ``command_index - 1`` (its completion resampled in the same
        step), which pairs it with the same command of another policy's evaluation (play.py's
        per-command ``world`` and ``command``)."""
        self.pos_error = torch.zeros(n, device=dev)
        self.rot_error = torch.zeros(n, device=dev)
        self._win = torch.zeros(n, 3, device=dev)
        """This command's reward window: sums of position and orientation errors, and steps."""
        # metrics of each world's last completed command (window means and final values): columns of one buffer
        self._last = torch.zeros(n, 4, device=dev)
        self.last = {k: self._last[:, j] for j, k in enumerate(("pos_window", "rot_window", "pos_final", "rot_final"))}
        self.has_completed = torch.zeros(n, dtype=torch.bool, device=dev)
        # the episode's commands, for the curriculum: sums of window means and their count
        self._episode = torch.zeros(n, 3, device=dev)
        self.episode_pos, self.episode_rot, self.episode_commands = self._episode.unbind(1)
        self.fallbacks = torch.zeros(1, dtype=torch.int32, device=dev)
        """Resamples that found no target above the ground and took the q_def EE pose."""
        # the resampling kernel's random states, one per world, seeded from torch's generator
        self._rng_states = torch.zeros(n, dtype=torch.int32, device=dev)
        seed = int(torch.randint(0, 2**31 - 1, (1,)).item())
        wp.launch(kernels.seed_states, dim=n, inputs=[seed, wp.from_torch(self._rng_states, dtype=wp.uint32)],
                  device=env.sim.device)
        self._no_map = torch.zeros(1, 1, device=dev)
        self.integral_gain = float(integral_gain)
        self.integral_start_s = float(integral_start_s)
        self.integral_limit = float(integral_limit)
        self.integral_max_error = float(integral_max_error)
        self.target_offset_w = torch.zeros(n, 3, 3, device=dev)
        """What the integral term adds to each observed target keypoint (world frame, m); zero
        while ``integral_gain`` is 0."""
        self.replay_probability = float(replay_probability)
        self.replay_min_error = float(replay_min_error)
        self.replay_buffer_size = size = int(replay_buffer_size)
        # the ring buffer's poses (heading frame of their episode's start; quaternions w, x, y, z) and
        # one spare row that the worlds with nothing to store write to, so that a push needs no sync
        self._replay_pos = torch.zeros(size + 1, 3, device=dev)
        self._replay_quat = torch.zeros(size + 1, 4, device=dev)
        self._replay_quat[:, 0] = 1.0
        self.replay_pushed = torch.zeros(1, dtype=torch.long, device=dev)
        """How many far-off commands have gone into the buffer (the newest ``replay_buffer_size`` stay)."""
        self.replayed = torch.zeros(1, dtype=torch.int32, device=dev)
        """Resamples that took a target from the buffer."""
        self.far_probability = float(far_probability)
        self.far_candidates = int(far_candidates)
        self.far_drawn = torch.zeros(1, dtype=torch.int32, device=dev)
        """Resamples that took the farthest of ``far_candidates`` targets."""
        self._sequence: tuple[torch.Tensor, torch.Tensor] | None = None
        self.best_pose_error = torch.zeros(n, 2, device=dev)
        """The smallest position (m) and orientation (rad) errors so far in this command (the
        separate-error representations' progress reward)."""
        self.pose_progress = torch.zeros(n, device=dev)
        """This step's gain in both errors, where both beat their best (else 0)."""
        self.update_keypoints()

    def integrator(self) -> dict[str, float]:
        """The integral term's settings, keyed as policy.json's ``command.integrator``."""
        return {key: getattr(self, param) for key, param in self.INTEGRATOR_PARAMS.items()}

    # --------------------------------------------------------------- geometry
    @staticmethod
    def _default_ee_pose(env) -> tuple[torch.Tensor, torch.Tensor]:
        """EE pose in the base frame at q_def: the safe fallback target."""
        mjm, sim = env.sim.mjm, env.sim
        d = mujoco.MjData(mjm)
        d.qpos[:] = sim.home_qpos
        mujoco.mj_kinematics(mjm, d)
        base = sim.base_body_id
        bq = torch.as_tensor(d.xquat[base], dtype=torch.float32)
        rel = torch.as_tensor(d.site_xpos[sim.ee_site_id] - d.xpos[base], dtype=torch.float32)
        pos_b = quat_apply_inverse(bq, rel)
        ee_q = torch.zeros(4, dtype=torch.float64)
        mujoco.mju_mat2Quat(ee_q.numpy(), d.site_xmat[sim.ee_site_id])
        quat_b = quat_mul(torch.cat((bq[:1], -bq[1:])), ee_q.float())
        return pos_b.to(env.device), quat_b.to(env.device)

    def set_targets(self, pos_w: torch.Tensor, quat_w: torch.Tensor) -> None:
        """Targets set from outside (probes, tests): every world's target pose, in place, with its
        keypoints and the current distances (the step's kernels then keep them up to date)."""
        self.target_pos_w.copy_(pos_w)
        self.target_quat_w.copy_(quat_w)
        self.target_keypoints_w.copy_(transform_points(self.target_pos_w, self.target_quat_w, self.keypoints_ee))
        self.update_keypoints()

    def set_target_sequence(self, pos_h: torch.Tensor | None, quat_h: torch.Tensor | None = None) -> None:
        """Fixed targets in place of drawn ones (an evaluation suite's): ``pos_h`` (num_worlds, K, 3)
        and ``quat_h`` (num_worlds, K, 4; w, x, y, z), in the heading frame of each world's episode
        start, as ``targets_in_start_heading`` gives them. The k-th command of an episode (k from 0
        at each reset) takes its world's k-th target, the K-th and later ones its last. Takes effect
        at the next resample; ``None``: drawn targets again. Set it before the env's step is
        captured (a CUDA graph keeps whether a sequence is on)."""
        if pos_h is None:
            self._sequence = None
            return
        n = self.env.num_envs
        pos_h = torch.as_tensor(pos_h, dtype=torch.float32, device=self.target_pos_w.device)
        quat_h = torch.as_tensor(quat_h, dtype=torch.float32, device=self.target_pos_w.device)
        if pos_h.ndim != 3 or pos_h.shape[0] != n or pos_h.shape[2] != 3 or quat_h.shape != (*pos_h.shape[:2], 4) \
                or pos_h.shape[1] < 1:
            raise ValueError(f"a target sequence is ({n}, K, 3) positions and ({n}, K, 4) quaternions, K >= 1; got "
                             f"{tuple(pos_h.shape)} and {tuple(quat_h.shape)}")
        self._sequence = (pos_h.contiguous(), torch.nn.functional.normalize(quat_h, dim=-1).contiguous())

    def _take_sequence(self, mask: torch.Tensor) -> None:
        """The worlds in ``mask`` take their sequence's next target (drawn ones are overwritten):
        pose, keypoints and the distances the progress reward starts from."""
        env, (pos_h, quat_h) = self.env, self._sequence
        k = self.episode_commands.long().clamp(max=pos_h.shape[1] - 1)
        rows = torch.arange(env.num_envs, device=k.device)
        heading = yaw_quat(env.reset_base_quat_w)
        pos_w = env.reset_base_pos_w + quat_apply(heading, pos_h[rows, k])
        quat_w = quat_mul(heading, quat_h[rows, k])
        self.target_pos_w.copy_(torch.where(mask[:, None], pos_w, self.target_pos_w))
        self.target_quat_w.copy_(torch.where(mask[:, None], quat_w, self.target_quat_w))
        keypoints = transform_points(self.target_pos_w, self.target_quat_w, self.keypoints_ee)
        self.target_keypoints_w.copy_(torch.where(mask[:, None, None], keypoints, self.target_keypoints_w))
        dist = torch.linalg.vector_norm(self.target_keypoints_w - self.keypoints_w, dim=-1)
        self.keypoint_dist.copy_(torch.where(mask[:, None], dist, self.keypoint_dist))
        self.best_dist.copy_(torch.where(mask[:, None], dist, self.best_dist))

    def update_keypoints(self) -> None:
        """Keypoints and distances from the current state and targets (the step's kernels keep
        them up to date themselves)."""
        s = self.env.state
        self.keypoints_w.copy_(transform_points(s.ee_pos_w, s.ee_quat_w, self.keypoints_ee))
        torch.linalg.vector_norm(self.target_keypoints_w - self.keypoints_w, dim=-1, out=self.keypoint_dist)

    @property
    def keypoint_error_b(self) -> torch.Tensor:
        """(N, 9): target minus current keypoint positions, in the current base frame."""
        diff = self.target_keypoints_w - self.keypoints_w
        if self.integral_gain > 0.0:
            diff = diff + self.target_offset_w
        return quat_apply_inverse(self.env.state.base_quat_w[:, None, :], diff).reshape(-1, 9)

    @property
    def command_b(self) -> torch.Tensor:
        """The observed command in ``representation``, (N, REPRESENTATIONS[representation])."""
        if self.representation == "keypoints":
            return self.keypoint_error_b
        s = self.env.state
        base_conj = quat_conj(s.base_quat_w)
        dp = quat_apply_inverse(s.base_quat_w, self.target_pos_w - s.ee_pos_w)
        q_cmd, q_ee = quat_mul(base_conj, self.target_quat_w), quat_mul(base_conj, s.ee_quat_w)
        return torch.cat((dp, rotation_difference(self.representation, q_cmd, q_ee)), dim=-1)

    def _pose_errors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """|p_ee - p_target| (m) and the angle of q_ee * conj(q_target) (rad), from the state."""
        s = self.env.state
        return (torch.linalg.vector_norm(s.ee_pos_w - self.target_pos_w, dim=-1),
                quat_error_angle(s.ee_quat_w, self.target_quat_w))

    @classmethod
    def adapt_config(cls, env_cfg, name: str) -> None:
        """With a separate-error ``representation``, the config's keypoint terms of command
        ``name`` give way to the representation's (same places, same weights): the observation
        ``keypoint_error`` to ``pose_error``, the critic's ``keypoint_best_dist`` to
        ``pose_best_error``, the rewards ``keypoint_tracking`` and ``keypoint_progress`` to
        ``pose_tracking`` (std 0.15, the paper's) and ``pose_progress``; a curriculum on the
        keypoint kernel's std goes (the paper's kernel is fixed). Idempotent: a run's recorded
        config, read back onto the task's, ends the same."""
        from wbpose.tasks.pose_tracking.mdp import curriculum, observations, rewards

        representation = (env_cfg.commands[name].params or {}).get("representation", "keypoints")
        if representation not in REPRESENTATIONS:
            raise ValueError(f"{name}: unknown representation {representation!r}; choose from "
                             f"{', '.join(REPRESENTATIONS)}")
        if representation == "keypoints":
            return
        mine = lambda t: (t.params or {}).get("command", "ee_pose") == name  # noqa: E731
        swaps = {observations.keypoint_error: ("pose_error", observations.pose_error, {}),
                 observations.keypoint_best_dist: ("pose_best_error", observations.pose_best_error, {}),
                 rewards.keypoint_tracking: ("pose_tracking", rewards.pose_tracking, {"std": 0.15}),
                 rewards.keypoint_progress: ("pose_progress", rewards.pose_progress, {})}
        groups = [group.terms for group in env_cfg.observations.values()] + [env_cfg.rewards]
        for terms in groups:
            for key, t in list(terms.items()):
                if t.func in swaps and mine(t):
                    new_key, func, params = swaps[t.func]
                    rebuilt = {}
                    for k, v in terms.items():  # the same place in the group: the observation layout
                        if k == key:
                            v = dataclasses.replace(v, func=func, params={**(v.params or {}), **params})
                            if func in (observations.pose_error, observations.pose_best_error):
                                v = dataclasses.replace(v, units="m, then the representation's rotation difference"
                                                        if func is observations.pose_error else "m, rad")
                            k = new_key
                        rebuilt[k] = v
                    terms.clear()
                    terms.update(rebuilt)
        for key, t in list(env_cfg.curriculum.items()):
            if t.func is curriculum.TrackingStd:
                del env_cfg.curriculum[key]

    # --------------------------------------------------------------- per step
    def update(self, dt: float) -> None:
        """The step's keypoints, distances, progress, errors, window sums and the metrics of
        commands that end now: one kernel (mdp/kernels.py)."""
        s, f = self.env.state, wp.from_torch
        wp.launch(kernels.command_update, dim=self.env.num_envs, device=self.env.sim.device, inputs=[
            float(dt), self.resampling_time_s - self.reward_window_s, self.resampling_time_s,
            f(s.ee_pos_w), f(s.ee_quat_w), f(self.target_pos_w), f(self.target_quat_w), f(self.target_keypoints_w),
            f(self.keypoints_ee), f(self.time_in_command), f(self.keypoints_w), f(self.keypoint_dist),
            f(self.best_dist), f(self.progress), f(self.pos_error), f(self.rot_error), f(self.in_window),
            f(self.ended), f(self._win), f(self._last), f(self.has_completed), f(self.just_completed),
            f(self._episode)])
        if self.integral_gain > 0.0:
            self._integrate(dt)
        if self.replay_probability > 0.0:
            self._store_hard()
        if self.representation != "keypoints":  # the kernel's errors of this step against the command's best
            err = torch.stack((self.pos_error, self.rot_error), dim=-1)
            better = (err < self.best_pose_error).all(-1)
            torch.mul((self.best_pose_error - err).sum(-1), better, out=self.pose_progress)
            torch.where(better[:, None], err, self.best_pose_error, out=self.best_pose_error)

    def _store_hard(self) -> None:
        """Into the replay buffer: the targets of the commands that end now (in training) with a
        window position error above ``replay_min_error``, in their episode's heading frame. Ring
        positions come from a cumulative sum, so nothing waits on the host."""
        env = self.env
        hard = self.just_completed & (self.last["pos_window"] > self.replay_min_error) & env.training_flag
        size = self.replay_buffer_size
        slot = torch.where(hard, (self.replay_pushed + torch.cumsum(hard, 0) - 1) % size, size)
        pos_h, quat_h = self.targets_in_start_heading()
        self._replay_pos.index_copy_(0, slot, pos_h)
        self._replay_quat.index_copy_(0, slot, quat_h)
        self.replay_pushed += hard.sum()

    def targets_in_start_heading(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Each world's target where the sampler drew it: in the heading frame of the base at its
        episode's start (x forward, z up): position (m) and orientation (w, x, y, z)."""
        env = self.env
        heading = yaw_quat(env.reset_base_quat_w)
        return (quat_apply_inverse(heading, self.target_pos_w - env.reset_base_pos_w),
                quat_mul(quat_conj(heading), self.target_quat_w))

    def _integrate(self, dt: float) -> None:
        """The integral term: from ``integral_start_s`` into the command, each keypoint closer than
        ``integral_max_error`` to its target adds ``integral_gain * dt`` times its error to its
        offset, whose length is held at ``integral_limit`` at most."""
        err = self.target_keypoints_w - self.keypoints_w
        on = (self.time_in_command >= self.integral_start_s)[:, None] & (self.keypoint_dist < self.integral_max_error)
        off = torch.addcmul(self.target_offset_w, on[..., None].to(err.dtype), err, value=self.integral_gain * dt)
        length = torch.linalg.vector_norm(off, dim=-1, keepdim=True)
        torch.mul(off, self.integral_limit / length.clamp(min=self.integral_limit), out=self.target_offset_w)

    # --------------------------------------------------------------- sampling
    def resample(self, mask: torch.Tensor) -> None:
        """New targets for the worlds in ``mask``: one Warp kernel (mdp/kernels.py) draws up to
        ``max_tries`` candidates per world and writes target pose, keypoints and distances in place."""
        env = self.env
        hmap = getattr(env, "height_map", None)
        grid = hmap.values if hmap is not None else self._no_map
        origin = hmap.origin if hmap is not None else (0.0, 0.0)
        spacing = hmap.spacing if hmap is not None else 1.0
        s, f = self.sampler, lambda t, dtype=wp.float32: wp.from_torch(t, dtype=dtype)  # noqa: E731
        fb_p, fb_q = self._fallback_host
        wp.launch(kernels.resample_targets, dim=env.num_envs, device=env.sim.device, inputs=[
            wp.from_torch(mask.contiguous(), dtype=wp.bool), f(self._rng_states, wp.uint32),
            f(s.pos), f(s.quat), f(s.bin_start, wp.int32), f(s.bin_count, wp.int32), f(s.nonempty_bins, wp.int32),
            f(self._offset_lo), f(self._offset_span), f(env.reset_base_pos_w), f(env.reset_base_quat_w),
            wp.vec3(*fb_p), wp.quat(fb_q[1], fb_q[2], fb_q[3], fb_q[0]),
            f(grid), int(hmap is not None), wp.vec2(*origin), float(spacing), float(self.min_height),
            self.max_tries, f(self.keypoints_ee), f(env.state.ee_pos_w), f(env.state.ee_quat_w),
            f(self.target_pos_w), f(self.target_quat_w), f(self.target_keypoints_w), f(self.keypoints_w),
            f(self.keypoint_dist), f(self.best_dist), f(self.fallbacks, wp.int32),
            self.replay_probability, wp.from_torch(env.training_flag.view(1), dtype=wp.bool),
            f(self._replay_pos[:-1]), f(self._replay_quat[:-1]), f(self.replay_pushed, wp.int64),
            f(self.replayed, wp.int32), self.far_probability, self.far_candidates, f(self.far_drawn, wp.int32)])
        if self._sequence is not None:
            self._take_sequence(mask)
        if self.representation != "keypoints":
            pe, re = self._pose_errors()
            torch.where(mask[:, None], torch.stack((pe, re), dim=-1), self.best_pose_error, out=self.best_pose_error)
        self.command_index.add_(mask.long())
        self.progress.masked_fill_(mask, 0.0)
        self.time_in_command.masked_fill_(mask, 0.0)
        self._win.masked_fill_(mask[:, None], 0.0)
        self.target_offset_w.masked_fill_(mask[:, None, None], 0.0)
        self.ended.logical_and_(~mask)
        self.in_window.logical_and_(~mask)

    def reset(self, mask: torch.Tensor) -> None:
        self._episode.masked_fill_(mask[:, None], 0.0)

    # --------------------------------------------------------------- metrics
    def episode_errors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mean window position (m) and orientation (rad) errors of the episode's completed
        commands, and how many there were (the curriculum reads these before a reset)."""
        count = self.episode_commands.clamp(min=1.0)
        return self.episode_pos / count, self.episode_rot / count, self.episode_commands

    def log(self) -> dict[str, torch.Tensor]:
        done = self.has_completed
        log = {
            "Metrics/position_error_window_m": masked_mean(self.last["pos_window"], done),
            "Metrics/orientation_error_window_deg": masked_mean(self.last["rot_window"], done) * (180.0 / math.pi),
            "Metrics/position_error_final_m": masked_mean(self.last["pos_final"], done),
            "Metrics/orientation_error_final_deg": masked_mean(self.last["rot_final"], done) * (180.0 / math.pi),
            # the means move by 0.1 m when one world of 4096 ends a command 400 m off (a world the
            # contact solver threw); the medians over worlds do not
            "Metrics/position_error_window_median_m": masked_median(self.last["pos_window"], done),
            "Metrics/orientation_error_window_median_deg": masked_median(self.last["rot_window"], done) * (180.0 / math.pi),
            "Metrics/fallback_targets_total": self.fallbacks.float().sum(),
        }
        if self.far_probability > 0.0:
            log["Metrics/far_targets_total"] = self.far_drawn.float().sum()
        if self.replay_probability > 0.0:
            log["Metrics/replayed_targets_total"] = self.replayed.float().sum()
            log["Metrics/replay_buffer_stored"] = self.replay_pushed.clamp(max=self.replay_buffer_size).float().sum()
        return log
