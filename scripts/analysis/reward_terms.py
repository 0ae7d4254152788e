"""What each reward term pays per step under an exported policy, with Gaussian action noise of the
given std added (roughly the training's exploration): mean and std over steps and worlds, and
the std of 24-step sums (one PPO rollout's worth of a world); then, per joint, the RMS of the
acceleration the joint_acc term penalises (MuJoCo's qacc at the step's last physics substep)
next to the RMS of the velocity change over the whole 20 ms policy step (legged_gym's finite
difference), and the share of steps that end with the joint's drive at its torque limit
(the MJCF's forcerange; drives with a DC-motor model, the legs, get none): where the penalty
comes from. CPU, pose_tracking_flat (every randomisation on),
64 worlds, one 12 s episode:

    python scripts/analysis/reward_terms.py [<noise std, 0.0>] [<policy, policies/pose_tracking_alma.pt>]
"""

import sys

import torch

from wbpose import tasks
from wbpose.envs import ManagerBasedRLEnv


def main(noise: float, policy: str, num_envs: int = 64, rollout: int = 24) -> None:
    torch.manual_seed(0)
    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs, cfg.device = num_envs, "cpu"
    env = ManagerBasedRLEnv(cfg)
    jit, rewards = torch.jit.load(policy), env.reward_manager
    values = {name: [] for name in rewards.active}
    total, acc_sq, fd_sq, at_limit = [], 0.0, 0.0, 0.0
    limit = torch.as_tensor(env.sim.mjm.actuator_forcerange[:, 1], dtype=torch.float32, device=env.device)
    state, prev_vel = env.state, env.state.joint_vel.clone()
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(env.max_episode_length):
            action = jit(obs["policy"])
            obs, reward, _, _ = env.step(action + noise * torch.randn_like(action))
            for name in rewards.active:
                values[name].append(rewards.step_values[name].clone())  # weighted, x dt
            total.append(reward.clone())
            acc_sq = acc_sq + state.joint_acc.square().mean(0)
            fd_sq = fd_sq + ((state.joint_vel - prev_vel) / env.step_dt).square().mean(0)
            prev_vel.copy_(state.joint_vel)
            at_limit = at_limit + (state.joint_torque.abs() >= 0.999 * limit).float().mean(0)
    print(f"{policy}, action noise std {noise}, {num_envs} worlds x {env.max_episode_length} steps")
    print(f"  {'term':20s} mean/step  std/step  std of {rollout}-step sums")
    for name, v in [*values.items(), ("total", total)]:
        x = torch.stack(v)  # (steps, worlds)
        sums = x[: len(x) // rollout * rollout].reshape(-1, rollout, num_envs).sum(1)
        print(f"  {name:20s} {x.mean():+.4f}   {x.std():.4f}    {sums.std():.4f}")
    steps = env.max_episode_length
    acc_rms, fd_rms = (acc_sq / steps).sqrt(), (fd_sq / steps).sqrt()
    print(f"  {'joint':12s} RMS qacc, last substep (rad/s^2)  RMS dv/dt over the policy step  share of ||qacc||^2"
          "  steps at the torque limit")
    # drives with a DC-motor model (the legs) have a speed-dependent limit below forcerange: no figure
    robot = env.sim.robot
    dc = [sat > 0 for sat in robot.saturation_effort] or [False] * len(robot.joint_names)
    for name, a, f, s, d in zip(robot.joint_names, acc_rms.tolist(), fd_rms.tolist(),
                                (at_limit / steps).tolist(), dc):
        limit_share = "     -" if d else f"{s:6.1%}"
        print(f"  {name:12s} {a:10.1f}  {f:10.1f}  {a * a / acc_rms.square().sum():6.1%}  {limit_share}")


def cli(argv: list[str]) -> int:
    from wbpose.cli import positional
    from wbpose.config import NON_NEGATIVE
    from wbpose.export import check_policy_path

    noise, policy = positional(argv, [("noise", float, 0.0, NON_NEGATIVE),
                                      ("policy", str, "policies/pose_tracking_alma.pt", None)])
    main(noise, str(check_policy_path(policy)))
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(cli))
