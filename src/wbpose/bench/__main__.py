"""Benchmarks that print figures: ``python -m wbpose.bench sim [--worlds 1024 4096 8192]``.

``sim``: physics steps/s of the ALMA model on a plane on the current device, for several world
counts. Two columns: raw mujoco_warp (``decimation`` calls of mjw.step captured in one graph on
CUDA) and ``Simulation.step()`` (the same plus the kinematics refresh the environment reads).
A physics step is one world advanced by one substep.
"""

from __future__ import annotations

import argparse
import sys
import time

import mujoco_warp as mjw
import torch
import warp as wp

from wbpose.robots import get
from wbpose.sim import SimCfg, make_simulation


def _timed(fn, steps: int, device: str) -> float:
    fn()  # warm-up (and graph capture)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def bench_sim(worlds: list[int], steps: int, device: str | None, decimation: int, robot: str) -> list[dict]:
    rows = []
    cfg_robot = get(robot)
    for n in worlds:
        sim = make_simulation(cfg_robot, SimCfg(num_worlds=n, device=device, decimation=decimation))

        def raw():
            for _ in range(decimation):
                mjw.step(sim.model, sim.data)

        if sim.use_graph:
            with wp.ScopedDevice(sim.device):
                raw()
                with wp.ScopedCapture() as cap:
                    raw()
            graph = cap.graph
            raw_fn = lambda: wp.capture_launch(graph)  # noqa: E731
        else:
            def raw_fn():
                with wp.ScopedDevice(sim.device):
                    raw()
        t_raw = _timed(raw_fn, steps, sim.device)
        sim.reset(torch.ones(n, dtype=torch.bool, device=sim.torch_device))
        t_sim = _timed(sim.step, steps, sim.device)
        unstable = int(sim.unstable().sum())
        rows.append({
            "worlds": n,
            "device": _device_name(sim.device),
            "raw_steps_per_s": n * decimation * steps / t_raw,
            "sim_steps_per_s": n * decimation * steps / t_sim,
            "policy_steps_per_s": n * steps / t_sim,
            "unstable_worlds": unstable,
        })
        del sim
    return rows


def _device_name(device: str) -> str:
    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"cpu ({torch.get_num_threads()} threads)"


def _si(x: float) -> str:
    return f"{x / 1e6:.2f}M" if x >= 1e6 else f"{x / 1e3:.1f}k"


def format_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["worlds", "physics steps/s (raw mjw)", "physics steps/s (Simulation.step)",
            "policy steps/s", "unstable", "device"]
    body = [[f"{r['worlds']}", _si(r["raw_steps_per_s"]), _si(r["sim_steps_per_s"]),
             _si(r["policy_steps_per_s"]), f"{r['unstable_worlds']}", r["device"]] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*b) for b in body])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wbpose.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sim", help="physics steps/s of the robot on a plane")
    p.add_argument("--worlds", type=int, nargs="+", default=None,
                   help="world counts (default 1024 4096 8192 on CUDA, 64 on CPU)")
    p.add_argument("--steps", type=int, default=None, help="policy steps timed per world count")
    p.add_argument("--device", default=None, help="cuda, cuda:<i> or cpu (default: CUDA when available)")
    p.add_argument("--decimation", type=int, default=4)
    p.add_argument("--robot", default="alma")
    p.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown to FILE")
    args = parser.parse_args(argv)
    try:
        from wbpose.sim import resolve_device

        device = resolve_device(args.device)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    cuda = device.startswith("cuda")
    worlds = args.worlds or ([1024, 4096, 8192] if cuda else [64])
    steps = args.steps or (200 if cuda else 20)
    rows = bench_sim(worlds, steps, device, args.decimation, args.robot)
    print(f"# python -m wbpose.bench sim  (robot {args.robot}, decimation {args.decimation}, "
          f"{steps} policy steps per row, dt {SimCfg.timestep})")
    print(format_table(rows))
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(format_table(rows, markdown=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
