"""Ship an exported policy with its evaluation: ``python -m wbpose.tools.ship [key=value ...]``.

    exported=<run>/exported     what ``play.py export=true`` wrote (policy.pt + policy.json)
    eval=<folder>               play.py JSON reports (scripts/evaluate.sh): flat.json, mass_<kg>.json,
                                terrains_level<k>.json, transitions.json (suite=transitions) and
                                deploy.py's deploy.json; any may be missing;
                                flat_no_integrator.json: the flat protocol with the command integrator
                                off, when the others ran with it
    name=pose_tracking_alma     out=policies   plot=true (histograms of flat.json, needs matplotlib)
    iterations=<N> gpu_minutes=<M> card=<GPU name> recipe=<one line: task, overrides, chunks>
    evaluation_from=<policies/<name>.json>
                                in place of eval=: the evaluation and training record of an earlier
                                ship of the same network, for a new export of its checkpoint (one
                                whose contract has more fields). Refused unless the two TorchScript
                                files compute the same actions and every value the earlier file
                                states is the same in the new export (PROSE fields may be reworded).

Writes ``<out>/<name>.pt`` (the TorchScript, unchanged), ``<out>/<name>.onnx`` (the export's ONNX
file, where it wrote one) and ``<out>/<name>.json``: the export's metadata plus ``evaluation``
(flat ground with the EE mass in [0, 2] kg, the added-mass sweep, each terrain type and all types
per level, deploy.py on C MuJoCo; mean / median / p90 of the window errors, commands, failures) and
``training``. Every file is written atomically; play.py with no arguments then evaluates it.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path
from typing import Any

from wbpose.cli import parse_overrides, resolve
from wbpose.config import NON_NEGATIVE
from wbpose.errors import ConfigError
from wbpose.export import load_policy_metadata, quiet_torchscript_deprecation
from wbpose.io import atomic_write_bytes, atomic_write_text, check_output_path, file_sha256

EXTRA = {"exported": "", "eval": "", "name": "pose_tracking_alma", "out": "policies", "plot": False,
         "iterations": 0, "gpu_minutes": 0.0, "card": "", "recipe": "", "evaluation_from": ""}
BOUNDS = {"iterations": NON_NEGATIVE, "gpu_minutes": NON_NEGATIVE}
FIGURES = ("position_error_window_cm", "orientation_error_window_deg", "position_error_final_cm",
           "orientation_error_final_deg")


WINDOW = FIGURES[:2]  # what per-terrain entries hold


def _read_report(path: Path, tool: str = "play.py", count: str = "commands") -> dict[str, Any]:
    """A report whose figures are all there (mean, median and p90 of each) over at least one
    command or target; else ConfigError, before anything is shipped."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read evaluation report {path}: {exc}") from None
    if not isinstance(data, dict) or count not in data:
        raise ConfigError(f"{path} is not a {tool} report (no {count!r})")
    _check_figures(data, FIGURES, f"{path}", count)
    for name, entry in (data.get("per_terrain") or {}).items():
        _check_figures(entry, WINDOW, f"{path}: per_terrain {name!r}", count)
    return data


def _check_figures(entry: Any, keys: tuple[str, ...], where: str, count: str) -> None:
    if not isinstance(entry, dict) or not isinstance(entry.get(count), int) or entry[count] < 1:
        raise ConfigError(f"{where}: no {count} evaluated (need at least one)")
    for key in keys:
        s = entry.get(key)
        if not isinstance(s, dict) or any(not isinstance(s.get(k), (int, float)) or math.isnan(s[k])
                                          for k in ("mean", "median", "p90")):
            raise ConfigError(f"{where}: {key} lacks its mean / median / p90")


def summarise(report: dict[str, Any]) -> dict[str, Any]:
    """A report without its per-command lists: counts and the statistics of each figure."""
    out = {k: report[k] for k in ("task", "commands", "episodes", "failures", "num_envs", "device", "integrator",
                                  "position_tail") if k in report}
    out.update({k: report[k] for k in FIGURES if k in report})
    return out


def summarise_deploy(path: Path) -> dict[str, Any]:
    """deploy.py's report (the exported policy alone on C MuJoCo) without its per-target lists."""
    report = _read_report(path, "deploy.py", "targets")
    keys = ("backend", "targets", "episode_targets", "fallen_targets", *FIGURES, "position_tail", "not_fallen",
            "inference_latency_ms", "integrator")
    return {k: report[k] for k in keys if k in report}


def collect_evaluation(folder: Path) -> dict[str, Any]:
    """flat, mass_sweep (kg -> figures) and terrains (level -> type -> figures) from play.py reports."""
    if not folder.is_dir():
        raise ConfigError(f"evaluation folder not found: {folder}")
    evaluation: dict[str, Any] = {}
    for name in ("flat", "flat_no_integrator"):  # the second: the same protocol, the command integrator off
        path = folder / f"{name}.json"
        if path.is_file():
            evaluation[name] = {"ee_added_mass_kg": [0.0, 2.0], **summarise(_read_report(path))}
    sweep = {}
    for path in sorted(folder.glob("mass_*.json")):
        m = re.fullmatch(r"mass_([0-9.]+)\.json", path.name)
        if m:
            sweep[m.group(1)] = summarise(_read_report(path))
    if sweep:
        evaluation["mass_sweep"] = dict(sorted(sweep.items(), key=lambda kv: float(kv[0])))
    terrains = {}
    for path in sorted(folder.glob("terrains_level*.json")):
        m = re.fullmatch(r"terrains_level(\d+)\.json", path.name)
        if m:
            report = _read_report(path)
            terrains[f"level_{m.group(1)}"] = {
                **{name: {"commands": r["commands"], "position_error_window_cm": r["position_error_window_cm"],
                          "orientation_error_window_deg": r["orientation_error_window_deg"]}
                   for name, r in report.get("per_terrain", {}).items()},
                "all types": summarise(report)}  # with the episodes that ended fallen
    if terrains:
        evaluation["terrains"] = terrains
    transitions = folder / "transitions.json"
    if transitions.is_file():  # the transition benchmark: its figures per move and over all moves
        report = _read_report(transitions)
        if "per_move" not in report:
            raise ConfigError(f"{transitions} is not a play.py suite=transitions report (it has no per_move)")
        evaluation["transitions"] = report["per_move"]
    deploy = folder / "deploy.json"
    if deploy.is_file():
        evaluation["deploy"] = summarise_deploy(deploy)
    if not evaluation:
        raise ConfigError(f"no reports (flat.json, mass_<kg>.json, terrains_level<k>.json, transitions.json, "
                          f"deploy.json) in {folder}")
    return evaluation


def markdown_table(evaluation: dict[str, Any]) -> str:
    """The evaluation as the README's table (window means, paper figures beside)."""
    from wbpose.apps.play import PAPER_FLAT_MEAN

    paper_sweep = {"2.5": (1.18, 6.99), "3.0": (1.89, 10.87), "3.5": (4.77, 22.54), "4.0": (10.69, 36.31),
                   "4.5": (15.33, 45.02)}
    rows = ["| evaluation | commands | position mean / median / p90 (cm) | orientation mean / median / p90 (deg) "
            "| paper mean |", "|---|---|---|---|---|"]

    def fmt(r, key):
        s = r[key]
        return f"{s['mean']:.2f} / {s['median']:.2f} / {s['p90']:.2f}"

    if "flat" in evaluation:
        r = evaluation["flat"]
        rows.append(f"| flat, EE mass U[0, 2] kg | {r['commands']} | {fmt(r, 'position_error_window_cm')} | "
                    f"{fmt(r, 'orientation_error_window_deg')} | {PAPER_FLAT_MEAN['position_error_window_cm']} cm / "
                    f"{PAPER_FLAT_MEAN['orientation_error_window_deg']} deg |")
    if "flat_no_integrator" in evaluation:
        r = evaluation["flat_no_integrator"]
        rows.append(f"| the same, the policy alone (no command integrator) | {r['commands']} | "
                    f"{fmt(r, 'position_error_window_cm')} | {fmt(r, 'orientation_error_window_deg')} | |")
    for kg, r in evaluation.get("mass_sweep", {}).items():
        p = paper_sweep.get(kg)
        ref = f"{p[0]} cm / {p[1]} deg" if p else ""
        rows.append(f"| flat, EE mass {kg} kg | {r['commands']} | {fmt(r, 'position_error_window_cm')} | "
                    f"{fmt(r, 'orientation_error_window_deg')} | {ref} |")
    for level, per_type in evaluation.get("terrains", {}).items():
        for name, r in per_type.items():
            rows.append(f"| {name}, {level.replace('_', ' ')} | {r['commands']} | {fmt(r, 'position_error_window_cm')} | "
                        f"{fmt(r, 'orientation_error_window_deg')} | |")
    if "deploy" in evaluation:
        r = evaluation["deploy"]
        rows.append(f"| {r.get('backend', 'C MuJoCo')}, deploy.py, no added mass ({r.get('fallen_targets', 0)} fallen) | "
                    f"{r['targets']} | {fmt(r, 'position_error_window_cm')} | {fmt(r, 'orientation_error_window_deg')} | |")
    return "\n".join(rows)


def check_name(name: str) -> None:
    """``name`` as the stem of the files written in out=: a plain file name, so that they land in
    out= itself (no '/', no '..') and are not hidden there (no leading '.', no empty name)."""
    if not name or name.startswith(".") or "/" in name or "\\" in name:
        raise ConfigError(f"name must be a plain file name (not empty, no '/', no leading '.'): the files are "
                          f"<out>/<name>.pt and .json; got {name!r}")


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), EXTRA, BOUNDS)
    check_name(str(args["name"]))
    exported = Path(str(args["exported"]))
    policy, meta_path = exported / "policy.pt", exported / "policy.json"
    if not args["exported"] or not policy.is_file() or not meta_path.is_file():
        raise ConfigError(f"exported=<folder with policy.pt and policy.json> is required (play.py export=true "
                          f"writes <run>/exported); got {exported}")
    meta = load_policy_metadata(policy, required=True)
    earlier = str(args["evaluation_from"])
    if bool(args["eval"]) == bool(earlier):
        raise ConfigError("give eval=<folder of play.py reports> (scripts/evaluate.sh writes one) or "
                          "evaluation_from=<an earlier ship's .json of the same network>, one of the two")
    if earlier and any(args[k] != EXTRA[k] for k in ("iterations", "gpu_minutes", "card", "recipe")):
        raise ConfigError("evaluation_from= carries the earlier file's training record too: leave out iterations=, "
                          "gpu_minutes=, card= and recipe=")
    if earlier and args["plot"]:
        raise ConfigError("plot=true draws the eval folder's flat.json; evaluation_from= has none (the earlier "
                          "histograms stay)")
    _check_torchscript(policy)
    # everything is read and checked before the first file in out/ is replaced
    if earlier:
        meta["evaluation"], meta["training"] = carried_record(Path(earlier), policy, meta)
    else:
        meta["evaluation"] = collect_evaluation(Path(str(args["eval"])))
        meta["training"] = {"iterations": int(args["iterations"]), "gpu_minutes": float(args["gpu_minutes"]),
                            "card": str(args["card"]), "recipe": str(args["recipe"])}
    table = markdown_table(meta["evaluation"])
    flat = Path(str(args["eval"])) / "flat.json"
    histograms = None
    if args["plot"] and flat.is_file():
        from wbpose.extras import require

        require("matplotlib", "plot=true")  # before out/ is written: a policy without its histograms
        histograms = _read_report(flat)
        if not isinstance(histograms.get("per_command"), dict) or \
                any(k not in histograms["per_command"] for k in ("pos_window_cm", "rot_window_deg")):
            raise ConfigError(f"plot=true: {flat} has no per_command errors (play.py writes them)")
    out = Path(str(args["out"]))
    name = str(args["name"])
    onnx = exported / "policy.onnx"
    for suffix in (".pt", ".json", ".onnx", "_errors.png"):
        check_output_path(out / f"{name}{suffix}")
    if not onnx.is_file() and (out / f"{name}.onnx").is_file():
        raise ConfigError(f"{exported} has no policy.onnx, and {out / (name + '.onnx')} is an earlier network's: "
                          f"export again (play.py export=true writes both) or remove it")
    meta["policy_sha256"] = file_sha256(policy)
    atomic_write_bytes(out / f"{name}.pt", policy.read_bytes())
    written = [out / f"{name}.pt"]
    if onnx.is_file():
        atomic_write_bytes(out / f"{name}.onnx", onnx.read_bytes())
        written.append(out / f"{name}.onnx")
    # the .json last: it names the .pt by its sha256, so a ship stopped before it leaves the pair refused
    atomic_write_text(out / f"{name}.json", json.dumps(meta, indent=2) + "\n")
    print(f"shipped {', '.join(str(p) for p in written)} and {out / (name + '.json')}")
    print(table)
    if histograms is not None:
        from wbpose.apps.media import save_histograms

        png = save_histograms(histograms, histograms["per_command"], out / f"{name}_errors.png")
        print(f"histograms written to {png}")
    return 0


_RECORD = ("evaluation", "training", "policy_sha256", "checkpoint")
"""Fields of a shipped policy.json that are not the contract: what was measured, how it was trained,
which file and which checkpoint path it came from."""


def carried_record(earlier: Path, policy: Path, meta: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``evaluation`` and ``training`` of an earlier ship (``earlier``: its .json, its .pt beside
    it), for ``policy`` and its new ``meta``: refused (ConfigError) unless both TorchScript files
    give the same actions and every contract field the earlier file states is the same in ``meta``."""
    if earlier.suffix != ".json" or not earlier.is_file():
        raise ConfigError(f"evaluation_from={earlier}: not a shipped policy's .json")
    old = load_policy_metadata(earlier.with_suffix(".pt"), required=True)
    if not isinstance(old.get("evaluation"), dict) or not isinstance(old.get("training"), dict):
        raise ConfigError(f"evaluation_from={earlier}: it has no evaluation and training record to carry over")
    reworded: list[str] = []
    for key, value in old.items():
        if key not in _RECORD:
            where = _first_difference(value, meta.get(key), key, reworded)
            if where:
                raise ConfigError(f"evaluation_from={earlier}: {where}: the new export states it otherwise, so "
                                  f"the earlier evaluation is not of this contract")
    _check_same_actions(earlier.with_suffix(".pt"), policy, int(meta["observation"]["dim"]), earlier)
    if reworded:
        print(f"worded otherwise than in {earlier} (the values all agree): {', '.join(reworded)}")
    return old["evaluation"], old["training"]


PROSE = ("rule", "definition", "timing", "command")
"""policy.json's fields that say in words what the values beside them mean (``keypoints.command``
is one; ``command`` as a section is a dict, never compared as text)."""


def _first_difference(old: Any, new: Any, path: str, reworded: list[str]) -> str:
    """Where ``new`` does not hold ``old``: a dict may have gained keys, everything else must match
    (floats and ints alike, to 1e-9 relative); '' when it holds it. The text of a field that
    explains the values in words (``PROSE``) may be worded otherwise; its path then goes to
    ``reworded``. Every other string (names, frames, units) must be the same."""
    if isinstance(old, dict):
        if not isinstance(new, dict):
            return path
        return next((w for k in old if (w := _first_difference(old[k], new.get(k), f"{path}.{k}", reworded))), "")
    if isinstance(old, list):
        if not isinstance(new, list) or len(new) != len(old):
            return path
        return next((w for i, (a, b) in enumerate(zip(old, new))
                     if (w := _first_difference(a, b, f"{path}[{i}]", reworded))), "")
    number = (int, float)
    if isinstance(old, number) and isinstance(new, number) and not isinstance(old, bool) and not isinstance(new, bool):
        return "" if math.isclose(old, new, rel_tol=1e-9, abs_tol=1e-12) else path
    if isinstance(old, str) and isinstance(new, str) and path.rsplit(".", 1)[-1] in PROSE:
        if new != old:
            reworded.append(path)
        return ""
    return "" if old == new and type(old) is type(new) else path


def _check_same_actions(old: Path, new: Path, dim: int, earlier: Path) -> None:
    import torch

    from wbpose.export import load_torchscript

    a, b = load_torchscript(old, "evaluation_from"), load_torchscript(new, "exported")
    obs = torch.randn(256, dim, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        if not torch.allclose(a(obs), b(obs), rtol=0.0, atol=1e-6):
            raise ConfigError(f"evaluation_from={earlier}: its policy computes other actions than {new}: "
                              f"another network, whose evaluation this is not")


def _check_torchscript(policy: Path) -> None:
    import torch

    try:
        with quiet_torchscript_deprecation():
            torch.jit.load(str(policy), map_location="cpu")
    except Exception as exc:
        raise ConfigError(f"{policy} is not a TorchScript policy: {exc}") from None


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
