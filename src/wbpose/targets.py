"""Evaluation targets, shared by play.py (on the simulation) and deploy.py (on C MuJoCo).

Targets are poses in the heading frame of the base at the episode's start (x forward, y left, z
up from the base, m; quaternions w, x, y, z), drawn as training draws them from the robot's arm
workspace and the command's settings (policy.json's ``command`` section, or the same fields of
the env's command term). The transition suite picks pairs of distant targets among them: the arm
jams on the body in exactly these moves, and a random draw has few of them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from wbpose.errors import ConfigError
from wbpose.utils.rings import NUM_BINS, cylinder_bins
from wbpose.utils.stats import percentiles, tail_shares

SUITES = ("transitions",)
"""The fixed target suites play.py and deploy.py run (``suite=``)."""
START = "start"
"""The label of an episode's first target in the transition suite (not reported as a move)."""


# ----------------------------------------------------------------------------- small math
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(q, float))
    return out


def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qc = np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)
    return rotate(qc, v)


def heading(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def angle_between(q_meas: np.ndarray, q_cmd: np.ndarray) -> float:
    dq = quat_mul(q_meas, np.array([q_cmd[0], -q_cmd[1], -q_cmd[2], -q_cmd[3]]))
    return 2.0 * math.atan2(float(np.linalg.norm(dq[1:])), abs(float(dq[0])))


# ----------------------------------------------------------------------------- drawn targets
def workspace_file(robot_name: str) -> Path:
    import importlib.util

    spec = importlib.util.find_spec("wbpose.tasks.pose_tracking")  # locates, does not import the task
    return Path(list(spec.submodule_search_locations)[0]) / f"workspace_{robot_name}.npz"


SAMPLER = "sampled: a ring, then a pose in it, above the ground"
"""The report's ``targets_from`` for drawn targets."""


def draw_targets(meta: dict, n: int, seed: int, base_height: float | None = None,
                 max_tries: int = 100) -> list[dict[str, Any]]:
    """Targets drawn as training draws them, in the start heading frame: a ring of the arm
    workspace uniformly, a pose of that ring uniformly, moved by a random body transform.

    With ``base_height`` (the standing base's height above the flat ground, m), a target lower
    than policy.json's ``command.min_height`` above the ground is drawn again, as training's
    terrain check does; without it, no target is refused. Each target is a dict: ``pos`` and
    ``quat`` (w, x, y, z) in the heading frame, and where they came from: ``workspace_index``,
    ``ring``, ``body_offset`` (m) and ``body_rpy`` (rad, XYZ)."""
    path = workspace_file(meta["robot"])
    try:
        with np.load(path) as f:
            pos_b, quat_b = f["pos"].astype(float), f["quat"].astype(float)
    except Exception as exc:
        raise ConfigError(f"cannot read the arm workspace {path}: {exc}") from None
    c = meta.get("command", {})
    num_bins = int(c.get("num_bins", NUM_BINS))
    ring, _ = cylinder_bins(pos_b, num_bins)
    members = [m for m in (np.flatnonzero(ring == i) for i in range(num_bins)) if len(m)]
    rng = np.random.default_rng(seed)
    xy, (z0, z1), a = c.get("body_offset_xy", 0.2), c.get("body_offset_z", (-0.3, 0.1)), c.get("body_offset_rpy",
                                                                                               math.pi / 6)
    lowest = -math.inf if base_height is None else float(c.get("min_height", 0.0)) - base_height
    out = []
    for _ in range(n):
        for _ in range(max_tries):
            ring_members = members[rng.integers(len(members))]
            i = int(ring_members[rng.integers(len(ring_members))])
            offset = np.array([rng.uniform(-xy, xy), rng.uniform(-xy, xy), rng.uniform(z0, z1)])
            rpy = rng.uniform(-a, a, 3)
            q_delta = np.empty(4)
            mujoco.mju_euler2Quat(q_delta, rpy, "XYZ")
            pos = offset + rotate(q_delta, pos_b[i])
            if pos[2] >= lowest:
                break
        else:
            raise ConfigError(f"no target above the ground in {max_tries} draws (base height {base_height} m)")
        out.append({"pos": pos, "quat": quat_mul(q_delta, quat_b[i]), "workspace_index": i, "ring": int(ring[i]),
                    "body_offset": offset, "body_rpy": rpy})
    return out


TRANSITION_REGIONS = {
    "front_low": lambda p: p[0] > 0.5 and p[2] < -0.25, "rear_high": lambda p: p[0] < 0.0 and p[2] > 0.5,
    "left_high": lambda p: p[1] > 0.4 and p[2] > 0.3, "right_low": lambda p: p[1] < -0.4 and p[2] < -0.15,
    "high": lambda p: p[2] > 0.8, "ground": lambda p: p[2] < -0.4,
    "left_front": lambda p: p[1] > 0.3 and p[0] > 0.4, "right_rear": lambda p: p[1] < -0.3 and p[0] < 0.0,
}
"""Regions of the start heading frame (x forward, y left, z up from the base, m) that the
transition suite moves between."""
TRANSITIONS = (("front_low", "rear_high"), ("rear_high", "front_low"), ("left_high", "right_low"),
               ("right_low", "left_high"), ("high", "ground"), ("ground", "high"),
               ("left_front", "right_rear"), ("right_rear", "left_front"))
"""The suite's moves: distant targets, low front to high rear, across the body, left to right,
high to ground level, and back."""


def transition_targets(meta: dict, per_move: int, seed: int, base_height: float,
                       candidates: int = 20000) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[str]]:
    """The transition suite: for each move of TRANSITIONS, ``per_move`` episodes of two targets,
    the first in the move's start region and the second in its end region, both drawn from
    training's target distribution (draw_targets, above the ground) with a fixed seed. Returns
    the targets in order and each one's label (START for the first of an episode, the move
    ``a->b`` for the second, whose figures the suite reports)."""
    pool = draw_targets(meta, candidates, seed, base_height)
    rng = np.random.default_rng(seed + 1)
    members = {name: [t for t in pool if inside(t["pos"])] for name, inside in TRANSITION_REGIONS.items()}
    short = [name for name, m in members.items() if len(m) < per_move]
    if short:
        raise ConfigError(f"the transition suite finds fewer than {per_move} targets in {', '.join(short)}; "
                          f"lower suite_moves")
    targets, labels = [], []
    for a, b in TRANSITIONS:
        for i, j in zip(rng.choice(len(members[a]), per_move, replace=False),
                        rng.choice(len(members[b]), per_move, replace=False)):
            for t, label in ((members[a][i], START), (members[b][j], f"{a}->{b}")):
                targets.append((t["pos"], t["quat"]))
                labels.append(label)
    return targets, labels


def sample_targets(meta: dict, n: int, seed: int, base_height: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """draw_targets' (position, quaternion) pairs."""
    return [(t["pos"], t["quat"]) for t in draw_targets(meta, n, seed, base_height)]


# ----------------------------------------------------------------------------- the suite's figures
def per_move(labels: list[str], pos_cm: list[float], rot_deg: list[float], fallen: list[bool],
             contact: list[float]) -> dict[str, Any]:
    """The suite's figures per move (its second targets) and over all moves (``all``): targets,
    falls, window errors and tail shares of the targets that have errors (a NaN error is a
    command the robot fell in before its end), the share over 20 cm or fallen, and the mean
    share of control steps with an arm link on the body."""
    moves = {}
    for name in [*dict.fromkeys(lb for lb in labels if lb != START), "all"]:
        sel = [i for i, lb in enumerate(labels) if lb != START and (name == "all" or lb == name)]
        pos = [pos_cm[i] for i in sel if math.isfinite(pos_cm[i])]
        rot = [rot_deg[i] for i in sel if math.isfinite(rot_deg[i])]
        failed = sum(1 for i in sel if fallen[i] or not pos_cm[i] <= 20.0)
        moves[name] = {"targets": len(sel), "fallen": int(sum(bool(fallen[i]) for i in sel)),
                       "position_error_window_cm": percentiles(pos),
                       "orientation_error_window_deg": percentiles(rot),
                       "position_tail": tail_shares(pos),
                       "over_20cm_or_fallen": failed / len(sel) if sel else math.nan,
                       "arm_body_contact_share": float(np.mean([contact[i] for i in sel])) if sel else math.nan}
    return moves


def format_per_move(moves: dict[str, Any]) -> str:
    """per_move's figures as a table, one move a row."""
    lines = [f"{'transition (its second target)':<30}{'targets':>8}{'fallen':>7}{'pos mean':>9}{'median':>8}"
             f"{'>5 cm':>7}{'>20 cm':>7}{'rot mean':>9}{'contact':>8}"]
    for name, r in moves.items():
        t = r["position_tail"]
        lines.append(f"{name:<30}{r['targets']:>8}{r['fallen']:>7}{r['position_error_window_cm']['mean']:>9.2f}"
                     f"{r['position_error_window_cm']['median']:>8.2f}{100 * t['over_5cm']:>6.1f}%"
                     f"{100 * t['over_20cm']:>6.1f}%{r['orientation_error_window_deg']['mean']:>9.2f}"
                     f"{100 * r['arm_body_contact_share']:>7.1f}%")
    return "\n".join(lines)
