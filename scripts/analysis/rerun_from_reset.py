"""A play.py report's far-off commands run again, each in the world it ran in (so with that world's
payload and terrain), but from a fresh reset at q_def: do they fail from the start every first command has,
or only from where the last target left the robot? As a control, every ``near_every``-th of the
commands that ended within ``far_cm`` goes through the same. Each target is set in the new
episode's heading frame (the report's ``per_command.target_heading_m`` / ``_quat``), the
integrator's offsets start at zero, and the errors are the command's own window means, as in
play.py. The policy, task, worlds
and seed are the report's (they decide each world's payload), and so are its terrain and level; CPU:

    python scripts/analysis/rerun_from_reset.py <report.json> [policy=policies/pose_tracking_alma.pt] [far_cm=5]
        [near_every=8]
"""

import math
import sys
from pathlib import Path

import numpy as np
import torch

from wbpose.apps import play
from wbpose.apps.common import build_configs, for_evaluation, load_task, make_env
from wbpose.export import load_policy_metadata
from wbpose.io import load_json
from wbpose.utils.math import quat_apply, quat_mul, yaw_quat


def pick_commands(per: dict, far_cm: float, near_every: int) -> tuple[list[dict], list[dict]]:
    rows = [dict(zip(per, values)) for values in zip(*per.values())]
    far = [r for r in rows if r["pos_window_cm"] > far_cm]
    near = [r for r in rows if r["pos_window_cm"] <= far_cm][::near_every]
    return far, near


def rerun(env, act, commands: list[dict]) -> list[dict]:
    """Each command again in its world from a fresh reset; in batches, one command per world each.
    Its errors are the command's own window means at its completion (``cmd.last``, as play.py)."""
    cmd = env.command_manager.primary
    n = env.num_envs
    queue: dict[int, list[dict]] = {}
    for r in commands:
        queue.setdefault(int(r["world"]), []).append(r)
    every = torch.ones(n, dtype=torch.bool, device=env.device)
    out = []
    for batch in range(max((len(q) for q in queue.values()), default=0)):
        env._reset(every, episode_ended=False)
        env.command_manager.resample(every)  # timers, windows and integrator offsets start again
        pos, quat = cmd.target_pos_w.clone(), cmd.target_quat_w.clone()
        heading = yaw_quat(env.reset_base_quat_w)
        here = [(w, q[batch]) for w, q in queue.items() if batch < len(q)]
        for w, r in here:
            pos[w] = env.reset_base_pos_w[w] + quat_apply(heading[w], torch.tensor(r["target_heading_m"]))
            quat[w] = quat_mul(heading[w], torch.tensor(r["target_heading_quat"]))
        cmd.set_targets(pos, quat)
        cmd.best_dist.copy_(cmd.keypoint_dist)  # the progress reward's start, from the new targets
        obs = env.get_observations()
        fell = torch.zeros(n, dtype=torch.bool, device=env.device)
        done = torch.zeros(n, dtype=torch.bool, device=env.device)
        while not bool((done | fell).all()):
            obs, _, _, extras = env.step(act(obs))
            fell |= extras["terminated"] & ~done
            done |= cmd.just_completed & ~fell
        for w, r in here:
            out.append({**r, "rerun_pos_cm": 100.0 * float(cmd.last["pos_window"][w]),
                        "rerun_rot_deg": math.degrees(float(cmd.last["rot_window"][w])), "rerun_fell": bool(fell[w])})
    return out


def summary(name: str, rows: list[dict], far_cm: float) -> None:
    kept = [r for r in rows if not r["rerun_fell"]]
    after = np.array([r["rerun_pos_cm"] for r in kept])
    print(f"{name}: {len(rows)} commands, {len(rows) - len(kept)} fell; before {np.mean([r['pos_window_cm'] for r in kept]):.2f} cm, "
          f"from a fresh reset {after.mean():.2f} cm / {np.mean([r['rerun_rot_deg'] for r in kept]):.2f} deg, "
          f"{100 * (after > far_cm).mean():.1f} % more than {far_cm:g} cm off")
    for place in sorted({r["place"] for r in kept}):
        m = np.array([r["place"] == place for r in kept])
        print(f"  place {place} in its episode: {m.sum()} commands, {100 * (after[m] > far_cm).mean():.1f} % more than "
              f"{far_cm:g} cm off, {after[m].mean():.2f} cm")


def main(argv: list[str]) -> int:
    from wbpose.cli import parse_overrides, resolve
    from wbpose.config import COUNT, POSITIVE
    from wbpose.errors import ConfigError
    from wbpose.export import check_policy_path

    paths = [a for a in argv if "=" not in a]
    opts = resolve(parse_overrides([a for a in argv if "=" in a]),
                   {"policy": "policies/pose_tracking_alma.pt", "far_cm": 5.0, "near_every": 8},
                   {"far_cm": POSITIVE, "near_every": COUNT})
    if len(paths) != 1 or not Path(paths[0]).is_file():
        raise ConfigError(f"give one play.py report (report.json), got {' '.join(paths) or 'none'}")
    report = load_json(paths[0], "play.py report")
    per = (report.get("per_command") if isinstance(report, dict) else None) or {}
    if "target_heading_quat" not in per:
        raise ConfigError(f"{paths[0]}: no per_command.target_heading_quat (not a play.py report, or an older one's)")
    far_cm, policy = float(opts["far_cm"]), str(check_policy_path(opts["policy"]))
    task = load_task(report["task"])
    overrides = {"num_envs": report["num_envs"], "seed": report["seed"], "device": "cpu", "backend": report["backend"],
                 "episodes": 1}
    overrides.update(play.integrator_overrides(task, load_policy_metadata(Path(policy)), overrides))
    env_cfg, _, _ = build_configs(task, overrides, play.EXTRA)
    env = make_env(for_evaluation(env_cfg))
    play.place_for_evaluation(env, "" if report["terrain"] == "all" else report["terrain"], report["level"])
    env.set_training(False)
    jit = torch.jit.load(policy, map_location="cpu")
    jit.eval()
    far, near = pick_commands(per, far_cm, int(opts["near_every"]))
    with torch.inference_mode():
        for name, rows in (("far-off commands", far), ("control: commands that ended near", near)):
            summary(name, rerun(env, lambda obs: jit(obs["policy"]), rows), far_cm)
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
