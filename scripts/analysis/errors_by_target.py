"""Where a play.py report's errors come from: its commands grouped by where each target was drawn
(``per_command.target_heading_m``: the heading frame of the base at the episode's start), by the
target's distance to the trunk's collision box (its surface, negative inside; the MJCF's ``base``
geom) and its height above the base origin, and by the command's place in its episode. Each row:
the commands, the share of them that end more than ``far_cm`` off, the window means, and the
row's share of all the position error. Where every report has the falls' targets
(``per_failure.target_heading_m``; reports of older play.py versions lack them), each row also counts the episodes that
fell in a command of that row, and the falls per 100 of its commands begun (ended or fallen).

    python scripts/analysis/errors_by_target.py <report.json> [more reports: pooled] [far_cm=5]
"""

import sys
from itertools import pairwise
from pathlib import Path

import mujoco
import numpy as np
from wbpose.errors import ConfigError
from wbpose.io import load_json
from wbpose.robots.alma import ALMA

TRUNK_BINS = (-1.0, 0.0, 0.1, 0.2, 0.3, 0.5, 10.0)
HEIGHT_BINS = (-2.0, 0.0, 0.2, 0.4, 0.6, 2.0)
PLANAR_BINS = (0.0, 0.3, 0.6, 0.9, 1.2, 5.0)  # the target's distance from the start base, in the ground plane


def trunk_box() -> tuple[np.ndarray, np.ndarray]:
    """Centre and half sizes of the trunk's box in the base frame (the box is not turned there)."""
    m = mujoco.MjModel.from_xml_path(str(ALMA.mjcf))
    g = m.geom("base")
    if int(g.type[0]) != mujoco.mjtGeom.mjGEOM_BOX or not np.allclose(g.quat, [1, 0, 0, 0]):
        raise SystemExit("the MJCF's 'base' geom is not an axis-aligned box")
    return np.array(g.pos), np.array(g.size)


def signed_box_distance(points: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(points - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def load(paths: list[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """The reports' commands (pos, rot, place, target) and, where every report has their targets,
    their falls (place, target); else None for the falls."""
    commands = {"pos": [], "rot": [], "place": [], "target": []}
    falls: dict[str, list] | None = {"place": [], "target": []}
    for path in paths:
        report = load_json(path, "play.py report")
        per = report.get("per_command") if isinstance(report, dict) else None
        if not isinstance(per, dict) or "target_heading_m" not in per:
            raise ConfigError(f"{path}: no per_command.target_heading_m (not a play.py report, or an older one's)")
        for key, field in (("pos", "pos_window_cm"), ("rot", "rot_window_deg"), ("place", "place"),
                           ("target", "target_heading_m")):
            commands[key] += per[field]
        fell = report.get("per_failure", {})
        if falls is not None and "target_heading_m" in fell:
            falls["place"] += fell["place"]
            falls["target"] += fell["target_heading_m"]
        else:
            falls = None
    for group in (commands, falls or {}):
        for k, v in group.items():
            group[k] = np.array(v).reshape(-1, 3) if k == "target" else np.array(v)
    return commands, falls


def table(title: str, key: np.ndarray, edges, pos: np.ndarray, rot: np.ndarray, far_cm: float,
          fall_key: np.ndarray | None = None) -> None:
    falls = "" if fall_key is None else f"{'falls':>7}{'/100':>6}"
    print(f"{title:<24}{'commands':>9}{'> far':>8}{'pos cm':>8}{'rot deg':>8}{'of error':>9}{falls}")
    for lo, hi in pairwise(edges):
        m = (key >= lo) & (key < hi)
        fell = 0 if fall_key is None else int(((fall_key >= lo) & (fall_key < hi)).sum())
        if not m.any() and not fell:
            continue
        row = f"{f'[{lo:g}, {hi:g})':<24}{m.sum():>9}"
        row += (f"{100 * (pos[m] > far_cm).mean():>7.1f}%{pos[m].mean():>8.2f}{rot[m].mean():>8.2f}"
                f"{100 * pos[m].sum() / pos.sum():>8.0f}%") if m.any() else " " * 33
        if fall_key is not None:
            row += f"{fell:>7}{100 * fell / (m.sum() + fell):>6.1f}"
        print(row)


def main(argv: list[str]) -> int:
    from wbpose.cli import parse_overrides, resolve
    from wbpose.config import POSITIVE

    paths = [a for a in argv if "=" not in a]
    far_cm = resolve(parse_overrides([a for a in argv if "=" in a]), {"far_cm": 5.0}, {"far_cm": POSITIVE})["far_cm"]
    if not paths:
        raise ConfigError("give one or more play.py reports (report.json ...)")
    for path in paths:
        if not Path(path).is_file():
            raise ConfigError(f"report not found: {path}")
    commands, falls = load(paths)
    pos, rot, target = commands["pos"], commands["rot"], commands["target"]
    centre, half = trunk_box()
    fallen = "" if falls is None else f"; {len(falls['place'])} falls"
    print(f"{len(pos)} commands: {pos.mean():.2f} cm / {rot.mean():.2f} deg, {100 * (pos > far_cm).mean():.1f} % "
          f"more than {far_cm:g} cm off (trunk box half sizes {np.round(half, 3).tolist()} m){fallen}")
    keys = (("to the trunk (m)", lambda t: signed_box_distance(t, centre, half), TRUNK_BINS),
            ("height (m)", lambda t: t[:, 2], HEIGHT_BINS),
            ("planar distance (m)", lambda t: np.linalg.norm(t[:, :2], axis=1), PLANAR_BINS))
    for title, of, edges in keys:
        table(title, of(target), edges, pos, rot, far_cm, None if falls is None else of(falls["target"]))
    table("place in episode", commands["place"], (1, 2, 3, 4, 100), pos, rot, far_cm,
          None if falls is None else falls["place"])
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
