"""A run's learning curve from evaluations of its checkpoints: ``python -m wbpose.tools.curve reports=<...>``.

    reports=<report.json>[,...]  play.py reports of checkpoints of one run, on one protocol (e.g. the
                                 flat one of docs/training.md); each names the checkpoint it played
    table=<curve.json>           the rows of an earlier call's json=, joined with the reports' (a
                                 report replaces the row of its iteration): a curve extended
                                 without keeping every report
    out=<curve.png>              the plot (needs matplotlib; none without it)
    json=<curve.json>            the table as JSON
    gpu_minutes=<i>@<m>[,...]    minutes of training at iteration i, for checkpoints that do not
                                 record their own training time (wbpose.rl.training_time) or
                                 are no longer kept

Prints, per checkpoint by iteration: the training minutes behind it (per device, from the
checkpoint's own record), the mean and median window errors, and the shares of commands more
than 5 and 20 cm off. The plot draws the position error (mean, median) and the tail shares
against the iteration, with the minutes on a second axis where they are known.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError
from wbpose.extras import require
from wbpose.io import atomic_path, atomic_write_text, check_output_path

EXTRA = {"reports": "", "table": "", "out": "", "json": "", "gpu_minutes": ""}


def _minutes_given(text: str) -> dict[int, float]:
    given = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        try:
            it, minutes = item.split("@")
            given[int(it)] = float(minutes)
        except ValueError:
            raise ConfigError(f"gpu_minutes: write <iteration>@<minutes>[,...], got {item!r}") from None
    return given


def protocol_of(report: dict[str, Any]) -> dict[str, Any]:
    """What a report's errors depend on besides the policy (compare.py's protocol and conditions,
    and the integrator), as a curve's row records it."""
    from wbpose.tools.compare import CONDITIONS, PROTOCOL

    return {k: report.get(k) for k in (*PROTOCOL, *CONDITIONS, "integrator") if k in report}


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    from wbpose.tools.compare import protocol_differences

    return [*protocol_differences(a, b), *(["integrator"] if a.get("integrator") != b.get("integrator") else [])]


def join_table(table: list[dict[str, Any]], rows: list[dict[str, Any]], source: str = "table") -> list[dict[str, Any]]:
    """An earlier curve's rows (``json=``) with new ones, by iteration, a new row replacing the
    table's at its iteration. ConfigError for a table that is not a curve's, or whose rows are of
    another protocol than each other's or the new ones'. (Which run a row is of is not checked: a
    checkpoint is often evaluated from a copy in another folder.)"""
    if not isinstance(table, list) or not all(isinstance(r, dict) and "iteration" in r for r in table):
        raise ConfigError(f"{source} is not a learning curve's table (python -m wbpose.tools.curve json=)")
    for r in table:
        if not isinstance(r.get("protocol"), dict):
            raise ConfigError(f"{source}: the row of iteration {r['iteration']} records no protocol")
    # every pair: a condition is compared only where both rows record it, so one row against the
    # rest would not do
    for k, a in enumerate(table):
        for b in table[k + 1:] + rows:
            if diff := _differences(a["protocol"], b["protocol"]):
                other = "the reports" if b in rows else f"iteration {b['iteration']}"
                raise ConfigError(f"{source}: iteration {a['iteration']} is of another protocol than {other} "
                                  f"({', '.join(diff)})")
    merged = {r["iteration"]: r for r in table}
    merged.update({r["iteration"]: r for r in rows})
    return [merged[i] for i in sorted(merged)]


def curve_rows(reports: list[Path], minutes_given: dict[int, float] | None = None) -> list[dict[str, Any]]:
    """One row per report, by iteration: the checkpoint's iteration and training time, the
    report's errors and tail shares. ConfigError for reports of different protocols, of a policy
    that is not a checkpoint, or of a checkpoint no longer here whose minutes are not given."""
    import torch

    from wbpose.rl import checkpoint_iteration, training_time

    rows, first = [], None
    for path in reports:
        try:
            report = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read report {path}: {exc}") from None
        if not isinstance(report, dict) or "position_tail" not in report or "policy" not in report:
            raise ConfigError(f"{path} is not a play.py report with tail shares")
        if first is not None:  # a curve's points differ in the checkpoint alone, the integrator included
            if diff := _differences(first[1], report):
                raise ConfigError(f"{path} and {first[0]} are different protocols ({', '.join(diff)})")
        first = first or (path, report)
        checkpoint = Path(report["policy"])
        iteration = checkpoint_iteration(checkpoint)
        if iteration is None:
            raise ConfigError(f"{path}: its policy {checkpoint} is not a checkpoint file (model_<it>.pt)")
        given, minutes = (minutes_given or {}).get(iteration), {}
        if checkpoint.is_file():
            seconds = training_time(torch.load(checkpoint, map_location="cpu", weights_only=False))
            minutes = {device: s / 60 for device, s in seconds.items()}
        elif given is None:  # a checkpoint moved or pruned since its evaluation: its minutes must be given
            raise ConfigError(f"{path}: its checkpoint {checkpoint} is not here; give its training minutes "
                              f"(gpu_minutes={iteration}@<minutes>)")
        if not minutes and given is not None:
            minutes = {"given": given}
        # <run>/model_<N>.pt: where it was evaluated from (a copy, a temporary folder) is not the curve's
        rows.append({"iteration": iteration, "checkpoint": f"{checkpoint.parent.name}/{checkpoint.name}",
                     "minutes": minutes,
                     "protocol": protocol_of(report),
                     "commands": report["commands"], "failures": report["failures"],
                     "position_cm": {k: report["position_error_window_cm"][k] for k in ("mean", "median")},
                     "orientation_deg": {k: report["orientation_error_window_deg"][k] for k in ("mean", "median")},
                     "over_5cm": report["position_tail"]["over_5cm"], "over_20cm": report["position_tail"]["over_20cm"]})
    return sorted(rows, key=lambda r: r["iteration"])


def format_rows(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'iteration':>9} {'minutes':>8} {'pos mean':>8} {'median':>7} {'rot mean':>8} {'median':>7} "
             f"{'>5 cm':>6} {'>20 cm':>6} {'fallen':>6}"]
    for r in rows:
        minutes = f"{sum(r['minutes'].values()):8.1f}" if r["minutes"] else f"{'-':>8}"
        lines.append(f"{r['iteration']:>9} {minutes} {r['position_cm']['mean']:8.2f} {r['position_cm']['median']:7.2f} "
                     f"{r['orientation_deg']['mean']:8.2f} {r['orientation_deg']['median']:7.2f} "
                     f"{100 * r['over_5cm']:5.1f}% {100 * r['over_20cm']:5.1f}% {r['failures']:>6}")
    return "\n".join(lines)


def plot_rows(rows: list[dict[str, Any]], path: Path, title: str) -> Path:
    require("matplotlib", "out=<png>")
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = [r["iteration"] for r in rows]
    fig, (ax, tail) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax.plot(its, [r["position_cm"]["mean"] for r in rows], "o-", label="mean")
    ax.plot(its, [r["position_cm"]["median"] for r in rows], "s-", label="median")
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("window position error (cm)")
    ax.legend(fontsize=8)
    tail.plot(its, [100 * r["over_5cm"] for r in rows], "o-", label="> 5 cm")
    tail.plot(its, [100 * r["over_20cm"] for r in rows], "s-", label="> 20 cm")
    tail.set_xlabel("iteration")
    tail.set_ylabel("commands (%)")
    tail.legend(fontsize=8)
    timed = [(r["iteration"], sum(r["minutes"].values())) for r in rows if r["minutes"]]
    if len(timed) >= 2:  # minutes as a second x axis, linear in the iterations between the known points
        import numpy as np

        known_it, known_min = map(np.asarray, zip(*timed))
        top = ax.secondary_xaxis("top", functions=(lambda x: np.interp(x, known_it, known_min),
                                                   lambda m: np.interp(m, known_min, known_it)))
        top.set_xlabel("training minutes", fontsize=8)
        # ticks within the known minutes only: beyond them the interpolation is flat and every
        # further tick would sit on the last point
        lo, hi = float(known_min.min()), float(known_min.max())
        eps = 1e-9 * max(1.0, hi - lo)
        ticks = [t for t in matplotlib.ticker.MaxNLocator(5).tick_values(lo, hi) if lo - eps <= t <= hi + eps]
        top.xaxis.set_major_locator(matplotlib.ticker.FixedLocator(ticks))
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), EXTRA)
    reports = [Path(s) for s in str(args["reports"]).split(",") if s.strip()]
    if not reports and not args["table"]:
        raise ConfigError("reports=<report.json>[,...] or table=<curve.json> is required (play.py reports of one "
                          "run's checkpoints, or an earlier curve's table)")
    table = None
    if args["table"]:
        try:
            table = json.loads(Path(args["table"]).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read table {args['table']}: {exc}") from None
    for key, suffix in (("out", ".png"), ("json", ".json")):
        if args[key]:
            check_output_path(Path(args[key]), key, (suffix,))
    if args["out"]:
        require("matplotlib", "out=<png>")  # before json= is written
    rows = curve_rows(reports, _minutes_given(str(args["gpu_minutes"])))
    if table is not None:
        rows = join_table(table, rows, str(args["table"]))
    if not rows:
        raise ConfigError(f"{args['table']}: an empty table, and no reports")
    print(format_rows(rows))
    if args["json"]:
        atomic_write_text(Path(args["json"]), json.dumps(rows, indent=1))
    if args["out"]:
        run = Path(rows[-1]["checkpoint"]).parent.name
        print(f"plot written to {plot_rows(rows, Path(args['out']), f'learning curve of {run}')}")
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
