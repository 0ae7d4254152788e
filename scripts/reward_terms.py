"""What each reward term pays per step under an exported policy, with Gaussian action noise of the
given std added (roughly the training's exploration): mean and std over steps and worlds, and
the std of 24-step sums (one PPO rollout's worth of a world). CPU, pose_tracking_flat (every
randomisation on), 64 worlds, one 12 s episode:

    python scripts/reward_terms.py [noise_std=0.0] [policy=policies/pose_tracking_alma.pt]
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
    total = []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(env.max_episode_length):
            action = jit(obs["policy"])
            obs, reward, _, _ = env.step(action + noise * torch.randn_like(action))
            for name in rewards.active:
                values[name].append(rewards.step_values[name].clone())  # weighted, x dt
            total.append(reward.clone())
    print(f"{policy}, action noise std {noise}, {num_envs} worlds x {env.max_episode_length} steps")
    print(f"  {'term':20s} mean/step  std/step  std of {rollout}-step sums")
    for name, v in [*values.items(), ("total", total)]:
        x = torch.stack(v)  # (steps, worlds)
        sums = x[: len(x) // rollout * rollout].reshape(-1, rollout, num_envs).sum(1)
        print(f"  {name:20s} {x.mean():+.4f}   {x.std():.4f}    {sums.std():.4f}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 0.0,
         sys.argv[2] if len(sys.argv) > 2 else "policies/pose_tracking_alma.pt")
