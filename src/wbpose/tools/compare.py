"""Two play.py evaluations, command by command: ``python -m wbpose.tools.compare a=<report> b=<report>``.

    a=<play.py report.json>   b=<play.py report.json>   the same protocol (task, terrain, level,
                              num_envs, seed; ground, backend and payload range where both
                              reports record them), two policies; or two deploy.py reports
                              (the same seed or targets file, hold_s and episode_targets):
                              target by target
    json=<file>               also write the comparison as JSON (atomically)

play.py records each completed command's world and its index in that world's stream of targets
(``per_command.world`` / ``.command``). Two evaluations with the same seed and worlds draw the same
targets in each world whatever their policies do, so the commands both completed pair up, and
the difference of the two policies is measured on the same targets: errors of the same command
under two policies are far more alike than those of two commands (on flat ground the logarithms
of the window errors correlate at about 0.8), so the paired figures resolve differences that the
two reports' means, each with a run-to-run spread, do not.

Prints, for the window position and orientation errors over the paired commands: each policy's
mean and median, the mean difference b - a with its 95 % interval (normal approximation), the
median ratio b / a, and the share of commands b tracks better; and the commands only one of the
two completed (the other fell, or ran out of episodes).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError
from wbpose.io import atomic_write_text, check_output_path, load_json

EXTRA = {"a": "", "b": "", "json": ""}
ERRORS = (("pos_window_cm", "position (cm)"), ("rot_window_deg", "orientation (deg)"))
PROTOCOL = ("task", "num_envs", "device", "seed", "terrain", "level")
# conditions that older reports do not record: checked where both reports have them
CONDITIONS = ("ground", "backend", "mass_range", "targets_from", "hold_s", "episode_targets")


def read_commands(path: str, key: str) -> tuple[dict[str, Any], dict[tuple[int, int], tuple[float, float]]]:
    """A play.py report and its commands, {(world, command index): (position cm, orientation deg)}."""
    if not path:
        raise ConfigError(f"{key}=<play.py report.json> is required")
    report = load_json(path, "play.py report")
    per = report.get("per_command") if isinstance(report, dict) else None
    if not isinstance(per, dict) or any(k not in per for k in ("pos_window_cm", "rot_window_deg")):
        if isinstance(report, dict) and report.get("evaluation") is None and "fallen_targets" in report:
            raise ConfigError(f"{path} is a deploy.py report without its per-target errors (per_command), "
                              "written by an older deploy.py; run it again")
        raise ConfigError(f"{path} is not a play.py or deploy.py report (no per_command errors)")
    if "world" not in per or "command" not in per:
        raise ConfigError(f"{path} does not say which command each error is (per_command.world / .command), "
                          "written by an older play.py; evaluate again")
    names = ("world", "command", "pos_window_cm", "rot_window_deg")
    for name in names:
        _check_column(per[name], name, path, integers=name in ("world", "command"))
    columns = [per[k] for k in names]
    if len({len(c) for c in columns}) != 1:
        raise ConfigError(f"{path}: per_command lists of different lengths")
    commands: dict[tuple[int, int], tuple[float, float]] = {}
    for world, index, pos, rot in zip(*columns, strict=True):
        if (world, index) in commands:
            raise ConfigError(f"{path}: command {index} of world {world} is recorded twice")
        commands[(world, index)] = (float(pos), float(rot))
    return report, commands


def _check_column(values: Any, name: str, path: str, integers: bool) -> None:
    """ConfigError naming the file and the field unless ``values`` is a list of numbers (integers
    for the world and command indices); JSON's true and false are no numbers here."""
    if not isinstance(values, list):
        raise ConfigError(f"{path}: per_command.{name} is {type(values).__name__} {values!r:.40}, not a list")
    kinds = int if integers else (int, float)
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, kinds):
            raise ConfigError(f"{path}: per_command.{name}[{i}] is {v!r:.40}, not "
                              f"{'an integer' if integers else 'a number'}")


def protocol_differences(ra: dict[str, Any], rb: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """{key: (a's, b's)} of the protocol two reports differ in (none: their errors compare)."""
    differs = {k: (ra.get(k), rb.get(k)) for k in PROTOCOL if ra.get(k) != rb.get(k)}
    differs.update({k: (ra[k], rb[k]) for k in CONDITIONS if k in ra and k in rb and ra[k] != rb[k]})
    return differs


def paired_figures(a: list[float], b: list[float]) -> dict[str, float]:
    diff = [y - x for x, y in zip(a, b, strict=True)]
    n = len(diff)
    sd = statistics.stdev(diff) if n > 1 else math.nan
    half = 1.96 * sd / math.sqrt(n) if n > 1 else math.nan
    ratios = [y / x for x, y in zip(a, b, strict=True) if x > 0.0]
    # the share of commands b tracks better, with its binomial 95 % interval: where the means'
    # interval is wide (a few commands far off carry them), this one says whether b is better
    # on most targets
    share = sum(d < 0.0 for d in diff) / n
    spread = 1.96 * math.sqrt(share * (1.0 - share) / n)
    mean = statistics.fmean(diff)
    return {"mean_a": statistics.fmean(a), "mean_b": statistics.fmean(b),
            "median_a": statistics.median(a), "median_b": statistics.median(b),
            "mean_difference": mean, "mean_difference_95": [mean - half, mean + half],
            "median_ratio": statistics.median(ratios) if ratios else math.nan,
            "share_b_better": share, "share_b_better_95": [share - spread, share + spread]}


def failures(report: dict) -> int | None:
    """Episodes ending fallen (play.py), or targets ending fallen (deploy.py)."""
    return report.get("failures", report.get("fallen_targets"))


def compare(ra: dict, ca: dict, rb: dict, cb: dict) -> dict[str, Any]:
    kinds = [r.get("evaluation", "play") for r in (ra, rb)]  # play.py's reports carry no "evaluation"
    if kinds[0] != kinds[1]:
        raise ConfigError(f"a is a {kinds[0]}.py report and b a {kinds[1]}.py one: their commands do not pair")
    differs = protocol_differences(ra, rb)
    if differs:
        raise ConfigError("the reports are of different protocols: " +
                          ", ".join(f"{k} {x!r} against {y!r}" for k, (x, y) in differs.items()))
    keys = sorted(ca.keys() & cb.keys())
    if not keys:
        raise ConfigError("no command is in both reports: not the same seed and worlds?")
    out: dict[str, Any] = {"evaluation": kinds[0], "paired": len(keys), "only_a": len(ca.keys() - cb.keys()),
                           "only_b": len(cb.keys() - ca.keys()), "failures_a": failures(ra), "failures_b": failures(rb)}
    for j, (name, _) in enumerate(ERRORS):
        out[name] = paired_figures([ca[k][j] for k in keys], [cb[k][j] for k in keys])
    return out


def format_comparison(result: dict, a: str, b: str) -> str:
    lines = [f"a: {a}", f"b: {b}",
             f"{result['paired']} commands in both; only in a {result['only_a']}, only in b {result['only_b']}; "
             f"{'targets' if result['evaluation'] == 'deploy' else 'episodes'} ending fallen: "
             f"a {result['failures_a']}, b {result['failures_b']}",
             f"{'window error':<20}{'mean a':>9}{'mean b':>9}{'b - a':>9}{'95 % interval':>20}"
             f"{'median a':>10}{'median b':>10}{'median b/a':>12}{'b better (95 %)':>22}"]
    for name, label in ERRORS:
        f = result[name]
        lo, hi = f["mean_difference_95"]
        s_lo, s_hi = (100.0 * x for x in f["share_b_better_95"])
        share = f"{100.0 * f['share_b_better']:.1f} % [{s_lo:.1f}, {s_hi:.1f}]"
        lines.append(f"{label:<20}{f['mean_a']:>9.3f}{f['mean_b']:>9.3f}{f['mean_difference']:>+9.3f}"
                     f"{f'[{lo:+.3f}, {hi:+.3f}]':>20}{f['median_a']:>10.3f}{f['median_b']:>10.3f}"
                     f"{f['median_ratio']:>12.3f}{share:>22}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), EXTRA)
    if args["json"]:
        check_output_path(args["json"], "json", (".json",))
    ra, ca = read_commands(str(args["a"]), "a")
    rb, cb = read_commands(str(args["b"]), "b")
    result = compare(ra, ca, rb, cb)
    print(format_comparison(result, str(args["a"]), str(args["b"])))
    if args["json"]:
        atomic_write_text(Path(args["json"]), json.dumps({"a": str(args["a"]), "b": str(args["b"]), **result}, indent=1) + "\n")
        print(f"written to {args['json']}")
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
