"""Reset states for the pose task, walked by a locomotion policy:
``python -m wbpose.tasks.locomotion.collect_states policy=<policy.pt> [key=value]``.

    policy=<policy.pt>    an exported locomotion policy (play.py export=true of a locomotion run)
    task=locomotion       the task whose env walks (its terrain is the one the states are for)
    per_cell=16           robots per terrain cell
    walk_s=4.0            seconds of random commands (the task's command sampler)
    stop_s=1.0            seconds of the stop command (zero velocity) after them
    max_tilt_deg=55.0     a robot whose base is tilted this much or more is not kept
    out=<file.npz>        where to write (default: the cache, where the pose task looks)
    force=false           collect again even where the cache holds this policy's states
    num_envs is set from the grid; device=, env.<path>=value as for play.py

Every cell of the task's terrain gets ``per_cell`` robots, spawned as the task resets them
(settled at q_def on their cell); the policy walks them with random commands for ``walk_s``,
then holds a stop command for ``stop_s``, and each robot's base pose, joint angles and
velocities (the full qpos and qvel) are recorded where it stands then, in the cell it stands
on. Kept: robots that never fell (no termination, no reset) and whose base tilt is under
``max_tilt_deg``; robots that walked off the grid are dropped. Interval events (pushes) are off:
the states are where the robot stands after its own walk.

The file is the initial-state format of ``wbpose.envs.initial_states`` (with qvel), its meta
naming the robot, the terrain's key (its seed and settings), the policy's SHA-256 and these
settings. By default it goes to ``initial_states.walked_path`` in the cache
(``$WBPOSE_CACHE`` or ``~/.cache/wbpose``): the pose task's reset (``ResetFromDataset``,
source settle) loads it when present, for the same robot and terrain, and says so in one line;
without it the settled states are used. A second run with the same policy, terrain and settings
finds the file and does nothing (``force=true`` collects again); another policy replaces it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from wbpose.config import COUNT, NON_NEGATIVE, Bound
from wbpose.errors import ConfigError

EXTRA = {"policy": "", "per_cell": 16, "walk_s": 4.0, "stop_s": 1.0, "max_tilt_deg": 55.0, "out": "",
         "force": False}
BOUNDS = {"per_cell": COUNT, "walk_s": NON_NEGATIVE, "stop_s": NON_NEGATIVE,
          "max_tilt_deg": Bound(low=0, low_open=True, high=180)}
DEFAULT_TASK = "locomotion"


def cells_of(terrain, xy):
    """(row, col) of the terrain cell under each xy (numpy (N, 2)), -1 off the grid."""
    import numpy as np

    cfg = terrain.cfg
    rel = (np.asarray(xy, dtype=float) - (np.asarray(terrain.corner) + cfg.border)) / cfg.cell_size
    idx = np.floor(rel).astype(int)
    inside = (idx[:, 0] >= 0) & (idx[:, 0] < cfg.num_rows) & (idx[:, 1] >= 0) & (idx[:, 1] < cfg.num_cols)
    idx[~inside] = -1
    return idx


def select_states(terrain, qpos, qvel, fell, max_tilt_deg: float):
    """The initial-state dataset of the robots' final states: (data, counts) with data the
    ``qpos``/``qvel``/``valid`` arrays per cell (as many slots as the fullest cell) and counts of
    kept, fallen, tilted and off-grid robots. ``qpos`` (N, nq), ``qvel`` (N, nv), ``fell`` (N,)
    torch tensors on the CPU."""
    import numpy as np
    import torch

    from wbpose.envs.initial_states import tilt_deg

    finite = torch.isfinite(qpos).all(1) & torch.isfinite(qvel).all(1)
    tilted = ~(tilt_deg(qpos[:, 3:7]) < max_tilt_deg)  # NaN counts as tilted
    cells = cells_of(terrain, qpos[:, :2].nan_to_num(1e9).numpy())
    off = cells[:, 0] < 0
    keep = (~fell & finite & ~tilted).numpy() & ~off
    rows, cols = terrain.cfg.num_rows, terrain.cfg.num_cols
    per = np.zeros((rows, cols), dtype=int)
    for r, c in cells[keep]:
        per[r, c] += 1
    k = max(int(per.max()), 1)
    data = {"qpos": np.zeros((rows, cols, k, qpos.shape[1]), np.float32),
            "qvel": np.zeros((rows, cols, k, qvel.shape[1]), np.float32),
            "valid": np.zeros((rows, cols, k), bool)}
    filled = np.zeros((rows, cols), dtype=int)
    for i in np.flatnonzero(keep):
        r, c = cells[i]
        s = filled[r, c]
        data["qpos"][r, c, s] = qpos[i].numpy()
        data["qvel"][r, c, s] = qvel[i].numpy()
        data["valid"][r, c, s] = True
        filled[r, c] += 1
    counts = {"robots": int(len(qpos)), "kept": int(keep.sum()), "fallen": int(fell.sum()),
              "tilted": int((tilted & ~fell).sum()), "off_grid": int((off & ~fell.numpy()).sum())}
    return data, counts


def main(argv: list[str]) -> int:
    import torch

    from wbpose.apps.common import build_configs, check_arguments, for_evaluation, load_task, make_env
    from wbpose.cli import parse_overrides
    from wbpose.envs import initial_states as ist
    from wbpose.export import check_policy_path, load_policy_metadata, load_torchscript
    from wbpose.io import check_output_path, file_sha256
    from wbpose.terrains import TerrainGenerator

    overrides = parse_overrides(argv)
    check_arguments(overrides, EXTRA, BOUNDS)
    if "num_envs" in overrides:
        raise ConfigError("num_envs= is set from the grid: cells x per_cell")
    if not overrides.get("policy"):
        raise ConfigError("policy=<policy.pt> is required: an exported locomotion policy (play.py export=true)")
    policy = check_policy_path(str(overrides["policy"]), "policy")
    policy_meta = load_policy_metadata(policy)
    load_torchscript(policy, "policy")  # refused in seconds, before the env is built
    task = load_task(overrides.get("task", DEFAULT_TASK))
    env_cfg, _, args = build_configs(task, {k: v for k, v in overrides.items() if k not in ("policy", "task")},
                                     EXTRA, BOUNDS)
    if env_cfg.scene.terrain is None:
        raise ConfigError(f"task {task.name!r} has no terrain: the states are collected per terrain cell "
                          f"(task=locomotion)")
    terrain = TerrainGenerator(env_cfg.scene.terrain)
    from wbpose.robots import get as get_robot

    robot = get_robot(env_cfg.scene.robot)
    out = Path(args["out"]) if args["out"] else ist.walked_path(robot, terrain)
    check_output_path(out, "out", (".npz",))
    sha = file_sha256(policy)
    settings = {"per_cell": args["per_cell"], "walk_s": args["walk_s"], "stop_s": args["stop_s"],
                "max_tilt_deg": args["max_tilt_deg"], "seed": env_cfg.seed}
    if out.is_file() and not args["force"]:
        try:
            _, meta = ist.load(out)
        except ValueError:
            meta = {}
        if meta.get("policy_sha256") == sha and meta.get("terrain_key") == terrain.key() and \
                meta.get("settings") == settings:
            print(f"walked states of this policy and terrain already in {out} (force=true collects again)")
            return 0

    rows, cols = terrain.cfg.num_rows, terrain.cfg.num_cols
    per_cell = args["per_cell"]
    env_cfg.scene.num_envs = rows * cols * per_cell
    # long enough that no time-out resets a robot before it is recorded
    env_cfg.episode_length_s = max(env_cfg.episode_length_s, args["walk_s"] + args["stop_s"] + 1.0)
    env_cfg = for_evaluation(env_cfg)
    env_cfg.events = {k: v for k, v in env_cfg.events.items() if v is None or v.mode != "interval"}
    env = make_env(env_cfg)
    cmd = env.command_manager.primary
    if not hasattr(cmd, "set_command"):
        raise ConfigError(f"task {task.name!r}: its command takes no stop command (set_command); use a locomotion task")
    dim = (policy_meta.get("observation") or {}).get("dim")
    if dim is not None and int(dim) != int(env.obs_buf["policy"].shape[-1]):
        raise ConfigError(f"policy={policy} reads {dim} observations; task {task.name!r} gives "
                          f"{int(env.obs_buf['policy'].shape[-1])}")
    jit = load_torchscript(policy, "policy", map_location=str(env.device))

    # world w on cell (w // (cols * per_cell), (w // per_cell) % cols): every cell gets per_cell robots
    w = torch.arange(env.num_envs, device=env.device)
    env.terrain_levels.copy_(w // (cols * per_cell))
    env.terrain_types.copy_((w // per_cell) % cols)
    obs, _ = env.reset(episode_ended=False)
    env.set_training(False)
    obs = env.get_observations()
    fell = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    walk, stop = round(args["walk_s"] / env.step_dt), round(args["stop_s"] / env.step_dt)
    print(f"walking {env.num_envs} robots on {rows} x {cols} cells: {walk} steps of random commands, {stop} "
          f"of the stop command")
    with torch.inference_mode():
        for i in range(walk + stop):
            if i == walk:
                cmd.set_command(torch.zeros(3, device=env.device))
            try:
                action = jit(obs["policy"])
            except RuntimeError as exc:
                raise ConfigError(f"policy={policy} cannot act on task {task.name!r}'s observation: "
                                  f"{str(exc).strip().splitlines()[0]}") from None
            obs, _, dones, _ = env.step(action)
            fell |= dones  # any reset (a fall, a diverged world) replaces the walked state
    qpos, qvel = env.sim.qpos.detach().cpu().clone(), env.sim.qvel.detach().cpu().clone()
    data, counts = select_states(terrain, qpos, qvel, fell.cpu(), args["max_tilt_deg"])
    meta = {"robot": robot.name, "terrain_key": terrain.key(), "terrain_seed": terrain.cfg.seed, "source": "walked",
            "task": task.name, "policy": str(policy), "policy_sha256": sha, "settings": settings, "counts": counts}
    out.parent.mkdir(parents=True, exist_ok=True)
    ist.save(out, data, meta)
    print(f"kept {counts['kept']} of {counts['robots']} robots ({100.0 * counts['kept'] / counts['robots']:.0f} %; "
          f"fallen {counts['fallen']}, tilted >= {args['max_tilt_deg']:g} deg {counts['tilted']}, "
          f"off the grid {counts['off_grid']}); {int((data['valid'].sum(-1) == 0).sum())} of {rows * cols} cells "
          f"without a state (the pose task starts those at q_def on the cell's centre)")
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
