"""Event terms of the pose-tracking task."""

from __future__ import annotations

import torch


def reset_to_default(env, joint_pos_noise: float = 0.0) -> None:
    """Reset states: standing at q_def on the spawn point, optionally perturbed joints.

    Writes the full-size reset buffers; the environment applies them where its mask is set.
    """
    if joint_pos_noise > 0.0:
        cols = env.sim.joint_qpos_slice()
        noise = (2.0 * torch.rand(env.num_envs, env.robot.num_joints, device=env.device) - 1.0) * joint_pos_noise
        env.reset_qpos[:, cols] += noise
