"""The pose-tracking task's own event: the arm's start from the pose workspace. Its other
events (reset states, payload, impulses, pushes) are the generic ones of
``wbpose.envs.mdp.events``, importable from here too (the names a run's params/env.yaml may hold).
"""

from __future__ import annotations

import torch

from wbpose.envs.mdp.events import (  # noqa: F401
    EEImpulse,
    RandomizeEEMass,
    ResetFromDataset,
    push_base,
    reset_to_default,
)


class RandomArmStart:
    """Reset: in a ``probability`` share of the worlds the arm starts (and its PD targets hold) in
    a configuration of the pre-sampled workspace, free of collision with the body, instead of
    where the reset term put it: episodes then begin from any arm configuration (the wrist
    turned to its end stops included), not only the first command's q_def. Only configurations
    whose end-effector is at least ``min_ee_height`` m above the base origin are drawn, so that
    the arm does not start in the ground. Runs after the reset term (it overwrites its arm
    columns); 0 leaves every reset as it was. Training only: until ``env.set_training(True)``
    (play, the probes) every arm starts where the reset term put it."""

    TRAINING_ONLY = True  # evaluations leave the term out (wbpose.apps.common.for_evaluation)

    def __init__(self, env, probability: float = 0.0, min_ee_height: float = 0.0,
                 workspace_file: str = "workspace_alma.npz", workspace_size: int = 10000):
        from wbpose.tasks.pose_tracking.workspace import arm_qpos_columns, load_or_generate, resolve_path

        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        self.probability = float(probability)
        if self.probability == 0.0:
            return
        self.cols = torch.as_tensor(arm_qpos_columns(env.sim.mjm, env.robot), dtype=torch.long, device=env.device)
        ws = load_or_generate(resolve_path(workspace_file), env.sim.mjm, env.robot, num_poses=workspace_size)
        keep = ws["pos"][:, 2] >= min_ee_height
        if not keep.any():
            raise ValueError(f"no workspace configuration has its end-effector {min_ee_height} m above the base")
        self.arm_q = torch.as_tensor(ws["joint_pos"][keep], device=env.device)

    def __call__(self, env) -> None:
        if self.probability == 0.0:
            return
        n = env.num_envs
        pick = (torch.rand(n, 1, device=env.device) < self.probability) & env.training_flag
        drawn = self.arm_q[torch.randint(len(self.arm_q), (n,), device=env.device)]
        env.reset_qpos[:, self.cols] = torch.where(pick, drawn, env.reset_qpos[:, self.cols])
