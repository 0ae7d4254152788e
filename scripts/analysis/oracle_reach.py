"""What plain joint control gives: each world's target is a workspace pose (no body transform) and
the arm's PD targets are set to the very joint angles that pose came from, legs at q_def. The
errors are what a policy must learn to remove (PD sag under gravity, the base sinking and
tilting under the arm). CPU, pose_tracking_flat, no pushes or EE impulses:

    python scripts/analysis/oracle_reach.py [<worlds, 32>] [<EE payload kg, 0.0>]
"""

import sys

import numpy as np
import torch

from wbpose.tasks.pose_tracking import workspace
from wbpose.utils.math import quat_apply, quat_apply_inverse, quat_error_angle, quat_mul

from probe_policy import make_env  # scripts/analysis/, beside this file


def main(num_envs: int = 32, mass: float = 0.0, rounds: int = 2, steps: int = 150) -> None:
    env = make_env(num_envs, mass=mass)
    cmd, s = env.command("ee_pose"), env.state
    ws = workspace.load_workspace(workspace.default_path(env.robot.name))[0]  # the shipped poses
    rng = np.random.default_rng(0)
    legs = len(env.robot.leg_joint_names)  # joint order: legs, then arm
    arm_def = s.default_joint_pos[legs:]
    pos_err, rot_err, arm_err, base_err = [], [], [], []
    for _ in range(rounds):
        env.reset()
        pick = rng.integers(0, len(ws["pos"]), num_envs)
        pos_b, quat_b = torch.as_tensor(ws["pos"][pick]), torch.as_tensor(ws["quat"][pick])
        joints = torch.as_tensor(ws["joint_pos"][pick])
        base_p, base_q = env.reset_base_pos_w, env.reset_base_quat_w
        cmd.set_targets(base_p + quat_apply(base_q, pos_b), quat_mul(base_q, quat_b))
        action = torch.zeros(num_envs, env.num_actions)
        action[:, legs:] = (joints - arm_def) / env.cfg.actions["joint_pos"].scale
        for _ in range(steps):
            env.step(action)
        pos_err.append((s.ee_pos_w - cmd.target_pos_w).norm(dim=-1))
        rot_err.append(quat_error_angle(s.ee_quat_w, cmd.target_quat_w).rad2deg())
        arm_err.append((quat_apply_inverse(s.base_quat_w, s.ee_pos_w - s.base_pos_w) - pos_b).norm(dim=-1))
        base_err.append(torch.stack(((s.base_pos_w - base_p).norm(dim=-1),
                                     quat_error_angle(s.base_quat_w, base_q).rad2deg()), -1))
    pe, re, ae, be = (torch.cat(x) for x in (pos_err, rot_err, arm_err, base_err))
    print(f"EE mass {mass} kg, {len(pe)} targets, after {steps * env.step_dt:.1f} s:")
    print(f"  position error mean {pe.mean() * 100:.2f} cm, median {pe.median() * 100:.2f}, "
          f"p90 {pe.quantile(0.9) * 100:.2f}; orientation error mean {re.mean():.2f} deg, median {re.median():.2f}")
    print(f"  EE vs its pose in the current base frame (the arm's own error): {ae.mean() * 100:.2f} cm; "
          f"base moved {be[:, 0].mean() * 100:.2f} cm and turned {be[:, 1].mean():.2f} deg")


def cli(argv: list[str]) -> int:
    from wbpose.cli import positional
    from wbpose.config import COUNT, NON_NEGATIVE

    num_envs, mass = positional(argv, [("worlds", int, 32, COUNT), ("payload_kg", float, 0.0, NON_NEGATIVE)])
    main(num_envs, mass)
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(cli))
