"""Headless rollouts.

Until a policy exists (trained with train.py), play holds the robot at its default pose q_def
(PD targets = q_def, zero action) on flat ground and reports how it stands: the smallest
end-to-end check that the robot, the simulation and the reporting work on this machine.

    python play.py [num_envs=16] [duration_s=4.0] [device=cpu|cuda] [report=<file.json>]
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from wbpose.cli import CliError, parse_overrides, resolve

DEFAULTS = {
    "num_envs": 16,
    "duration_s": 4.0,
    "settle_s": 1.0,
    "device": "",
    "robot": "alma",
    "report": "logs/play/standing.json",
}


def stand(num_envs: int, duration_s: float, settle_s: float, device: str | None, robot: str) -> dict:
    from wbpose.robots import get
    from wbpose.sim import SimCfg, make_simulation

    sim = make_simulation(get(robot), SimCfg(num_worlds=num_envs, device=device))
    settle = int(round(settle_s / sim.step_dt))
    steps = int(round(duration_s / sim.step_dt))
    for _ in range(settle):
        sim.step()
    z0 = sim.qpos[:, 2].clone()
    ee = sim.view("site_xpos")[:, sim.ee_site_id]
    ee0 = (ee - sim.qpos[:, :3]).clone()
    dev_max = torch.zeros(num_envs, device=sim.torch_device)
    feet_down = torch.zeros(num_envs, device=sim.torch_device)
    unstable = torch.zeros(num_envs, dtype=torch.bool, device=sim.torch_device)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
        dev_max = torch.maximum(dev_max, (sim.qpos[:, 2] - z0).abs())
        feet_down += (sim.contact_forces("feet")[..., 2].abs() > 1.0).all(1).float()
        unstable |= sim.unstable()
    if sim.torch_device.type == "cuda":
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - t0
    ee_drift = ((ee - sim.qpos[:, :3]) - ee0).norm(dim=1)
    return {
        "what": "standing at q_def (no policy yet), flat ground",
        "robot": robot,
        "device": sim.device,
        "num_envs": num_envs,
        "duration_s": steps * sim.step_dt,
        "settled_base_height_m": float(z0.mean()),
        "max_base_height_change_m": float(dev_max.max()),
        "all_feet_down_fraction": float(feet_down.mean() / max(steps, 1)),
        "ee_drift_in_base_m": float(ee_drift.max()),
        "unstable_worlds": int(unstable.sum()),
        "policy_steps_per_s": num_envs * steps / elapsed,
    }


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), DEFAULTS)
    if args["num_envs"] < 1:
        raise CliError("num_envs must be >= 1")
    from wbpose.sim import resolve_device

    try:
        device = resolve_device(args["device"] or None)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        from wbpose.robots import get

        get(args["robot"])
    except KeyError as exc:
        raise CliError(exc.args[0]) from None
    result = stand(args["num_envs"], args["duration_s"], args["settle_s"], device, args["robot"])
    width = max(len(k) for k in result)
    for key, value in result.items():
        shown = f"{value:.4f}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")
    report = Path(args["report"])
    report.parent.mkdir(parents=True, exist_ok=True)
    tmp = report.with_name(report.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, report)
    print(f"report written to {report}")
    return 0
