"""Do the exported file on C MuJoCo (deploy.py) and the policy in the environment (play.py) track
the same targets alike? A play.py report's complete episodes become a targets file for deploy.py
(each target in its episode's start heading frame, where play.py's sampler drew it), and the two
reports are then paired target by target: a difference of sampled target sets, which moves a
tail-dominated mean by more than a centimetre at 300 targets, is taken out of the comparison.

    python scripts/analysis/deploy_parity.py targets play=<play report.json> out=<targets.json> [episodes=200]
    python deploy.py policy=<policy.pt> targets=<targets.json> episode_targets=<commands per episode> report=<deploy.json>
    python scripts/analysis/deploy_parity.py compare play=<play report.json> deploy=<deploy.json> [episodes=200]

Only episodes whose commands all completed are taken (none fell, none was cut by the rollout's
end), in the order of their worlds, so that deploy.py resets where play.py's episodes did.
"""

import json
import sys
from collections import defaultdict

import numpy as np

from wbpose.tools.compare import paired_figures


def complete_episodes(per: dict, per_episode: int) -> list[list[int]]:
    """Indices into ``per_command`` of each complete episode, its commands in order."""
    by_world = defaultdict(list)
    for i, w in enumerate(per["world"]):
        by_world[w].append(i)
    episodes = []
    for w in sorted(by_world):
        rows = sorted(by_world[w], key=lambda i: per["command"][i])
        j = 0
        while j + per_episode <= len(rows):
            run = rows[j:j + per_episode]
            places = [per["place"][i] for i in run]
            consecutive = per["command"][run[-1]] - per["command"][run[0]] == per_episode - 1
            if places == list(range(1, per_episode + 1)) and consecutive:
                episodes.append(run)
                j += per_episode
            else:
                j += 1
    return episodes


def commands_per_episode(report: dict) -> int:
    return max(report["per_command"]["place"])


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("targets", "compare"):
        print(__doc__)
        return 2
    args = dict(a.split("=", 1) for a in argv[1:])
    play = json.load(open(args["play"]))
    per, k = play["per_command"], commands_per_episode(play)
    episodes = complete_episodes(per, k)[: int(args.get("episodes", 200))]
    picked = [i for ep in episodes for i in ep]
    if argv[0] == "targets":
        targets = [{"pos": per["target_heading_m"][i], "quat": per["target_heading_quat"][i]} for i in picked]
        with open(args["out"], "w") as f:
            json.dump(targets, f)
        print(f"{len(targets)} targets of {len(episodes)} complete episodes, {k} per episode: "
              f"run deploy.py with targets={args['out']} episode_targets={k}")
        return 0
    dep = json.load(open(args["deploy"]))["per_command"]
    a = np.array([per["pos_window_cm"][i] for i in picked], float)
    b = np.array(dep["pos_window_cm"], float)
    if len(b) != len(a):
        print(f"the deploy report has {len(b)} targets, the play report's {len(episodes)} episodes {len(a)}")
        return 2
    fallen = np.array(dep["fallen"], bool)
    ok = np.isfinite(b) & ~fallen
    f = paired_figures(a[ok].tolist(), b[ok].tolist())
    lo, hi = f["mean_difference_95"]
    print(f"{len(a)} targets, {int(fallen.sum())} fallen on C MuJoCo")
    print(f"window position error: play.py {f['mean_a']:.2f} / {f['median_a']:.2f} cm, "
          f"deploy.py {f['mean_b']:.2f} / {f['median_b']:.2f} cm (mean / median)")
    print(f"deploy - play {f['mean_difference']:+.2f} cm [{lo:+.2f}, {hi:+.2f}], "
          f"{100 * f['share_b_better']:.1f} % of the targets better on C MuJoCo, "
          f"log errors correlate at {np.corrcoef(np.log(a[ok]), np.log(b[ok]))[0, 1]:.2f}")
    print(f"over 20 cm: play.py {int((a > 20).sum())}, deploy.py {int((b[ok] > 20).sum())}, "
          f"both {int(((a > 20) & (b > 20)).sum())}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
