"""Pre-sample a robot's arm workspace: ``python -m wbpose.tools.workspace [key=value ...]``.

    robot=alma            the registered robot
    out=<file.npz>        default: workspace_<robot>.npz beside tasks/pose_tracking/workspace.py,
                          the file the pose-tracking task loads
    num=10000 seed=0      poses kept, and the seed of the arm joints' draws

The arm's joints are drawn uniformly over their ranges with the base fixed and the legs at q_def;
configurations in which the robot touches itself are rejected (tasks/pose_tracking/workspace.py).
Prints the acceptance rate and the occupancy of the rings commands are drawn from.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from wbpose.cli import parse_overrides, resolve, run
from wbpose.config import COUNT, NON_NEGATIVE
from wbpose.io import check_output_path


def main(argv: list[str]) -> int:
    from wbpose.apps.common import check_robot
    from wbpose.robots import get

    # before the imports below, which load Warp and the simulation (seconds); num=0: not given.
    # numpy's generator takes no negative seed.
    args = resolve(parse_overrides(argv), {"robot": "alma", "out": "", "num": 0, "seed": 0},
                   {"num": COUNT, "seed": NON_NEGATIVE})
    check_robot(args["robot"], "robot")
    robot = get(args["robot"])

    from wbpose.sim import build_model
    from wbpose.tasks.pose_tracking.workspace import (
        NUM_POSES, _meta, _sample, default_path, model_key, save_workspace)
    from wbpose.utils.rings import NUM_BINS, cylinder_bins

    args["num"] = args["num"] or NUM_POSES
    out = Path(args["out"]) if args["out"] else default_path(robot.name)
    # before the model is compiled and the poses drawn; .npz, which np.savez would otherwise append
    check_output_path(out, "out", (".npz",))
    mjm = build_model(robot)
    t0 = time.perf_counter()
    data, drawn = _sample(mjm, robot, args["num"], args["seed"])
    elapsed = time.perf_counter() - t0
    save_workspace(out, data, _meta(robot, args["num"], args["seed"], model_key(mjm, robot), drawn))
    bins, r_max = cylinder_bins(data["pos"])
    share = 100.0 * np.bincount(bins, minlength=NUM_BINS) / len(bins)
    print(f"{args['num']} poses from {drawn} draws (acceptance {100.0 * args['num'] / drawn:.1f} %) "
          f"in {elapsed:.2f} s -> {out} ({out.stat().st_size / 1024:.0f} KiB)")
    print(f"r_max {r_max:.3f} m; bin occupancy (%): " + ", ".join(f"{s:.1f}" for s in share))
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
