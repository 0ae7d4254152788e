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

from wbpose.cli import parse_overrides, resolve
from wbpose.config import COUNT
from wbpose.errors import ConfigError
from wbpose.io import atomic_write_text, check_output_path, load_json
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
        raise ConfigError("give a stage, targets or compare (--help: what each does)")
    needed = {"targets": {"play": "", "out": ""}, "compare": {"play": "", "deploy": ""}}[argv[0]]
    args = resolve(parse_overrides(argv[1:]), {**needed, "episodes": 200}, {"episodes": COUNT})
    missing = [k for k in needed if not args[k]]
    if missing:
        raise ConfigError(f"{argv[0]} needs {' '.join(k + '=<...>' for k in missing)}")
    if argv[0] == "targets":
        check_output_path(args["out"], "out")
    play = load_json(args["play"], "play.py report")
    if not isinstance(play, dict) or not all(k in (play.get("per_command") or {}) for k in ("world", "command", "place")):
        raise ConfigError(f"{args['play']}: no per_command world, command and place (not a play.py report, or an older one's)")
    per, k = play["per_command"], commands_per_episode(play)
    episodes = complete_episodes(per, k)[: int(args.get("episodes", 200))]
    picked = [i for ep in episodes for i in ep]
    if argv[0] == "targets":
        targets = [{"pos": per["target_heading_m"][i], "quat": per["target_heading_quat"][i]} for i in picked]
        atomic_write_text(args["out"], json.dumps(targets))
        print(f"{len(targets)} targets of {len(episodes)} complete episodes, {k} per episode: "
              f"run deploy.py with targets={args['out']} episode_targets={k}")
        return 0
    dep = load_json(args["deploy"], "deploy.py report")
    dep = dep.get("per_command") if isinstance(dep, dict) else None
    if not isinstance(dep, dict) or "pos_window_cm" not in dep:
        raise ConfigError(f"{args['deploy']}: no per_command errors (not a deploy.py report)")
    a = np.array([per["pos_window_cm"][i] for i in picked], float)
    b = np.array(dep["pos_window_cm"], float)
    if len(b) != len(a):
        raise ConfigError(f"the deploy report has {len(b)} targets, the play report's {len(episodes)} episodes {len(a)}")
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
    from wbpose.cli import run

    sys.exit(run(main))
