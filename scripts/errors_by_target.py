"""Where a play.py report's errors come from: its commands grouped by where each target was drawn
(``per_command.target_heading_m``: the heading frame of the base at the episode's start), by the
target's distance to the trunk's collision box (its surface, negative inside; the MJCF's ``base``
geom) and its height above the base origin, and by the command's place in its episode. Each row:
the commands, the share of them that end more than ``far_cm`` off, the window means, and the
row's share of all the position error.

    python scripts/errors_by_target.py <report.json> [more reports: pooled] [far_cm=5]
"""

import json
import sys
from itertools import pairwise
from pathlib import Path

import mujoco
import numpy as np
from wbpose.robots.alma import ALMA

TRUNK_BINS = (-1.0, 0.0, 0.1, 0.2, 0.3, 0.5, 10.0)
HEIGHT_BINS = (-2.0, 0.0, 0.2, 0.4, 0.6, 2.0)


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


def load(paths: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pos, rot, place, target = [], [], [], []
    for path in paths:
        per = json.loads(Path(path).read_text())["per_command"]
        if "target_heading_m" not in per:
            raise SystemExit(f"{path}: no per_command.target_heading_m (play.py writes it since 2026-12-20)")
        pos += per["pos_window_cm"]
        rot += per["rot_window_deg"]
        place += per["place"]
        target += per["target_heading_m"]
    return np.array(pos), np.array(rot), np.array(place), np.array(target).reshape(-1, 3)


def table(title: str, key: np.ndarray, edges, pos: np.ndarray, rot: np.ndarray, far_cm: float) -> None:
    print(f"{title:<24}{'commands':>9}{'> far':>8}{'pos cm':>8}{'rot deg':>8}{'of error':>9}")
    for lo, hi in pairwise(edges):
        m = (key >= lo) & (key < hi)
        if m.any():
            print(f"{f'[{lo:g}, {hi:g})':<24}{m.sum():>9}{100 * (pos[m] > far_cm).mean():>7.1f}%"
                  f"{pos[m].mean():>8.2f}{rot[m].mean():>8.2f}{100 * pos[m].sum() / pos.sum():>8.0f}%")


def main(argv: list[str]) -> int:
    far_cm = 5.0
    paths = []
    for arg in argv:
        if arg.startswith("far_cm="):
            far_cm = float(arg.split("=", 1)[1])
        else:
            paths.append(arg)
    if not paths:
        print(__doc__)
        return 2
    pos, rot, place, target = load(paths)
    centre, half = trunk_box()
    print(f"{len(pos)} commands: {pos.mean():.2f} cm / {rot.mean():.2f} deg, {100 * (pos > far_cm).mean():.1f} % "
          f"more than {far_cm:g} cm off (trunk box half sizes {np.round(half, 3).tolist()} m)")
    table("to the trunk (m)", signed_box_distance(target, centre, half), TRUNK_BINS, pos, rot, far_cm)
    table("height (m)", target[:, 2], HEIGHT_BINS, pos, rot, far_cm)
    table("place in episode", place, (1, 2, 3, 4, 100), pos, rot, far_cm)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
