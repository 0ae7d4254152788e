"""Benchmarks that print figures: ``python -m wbpose.bench <benchmark> [key=value ...]``.

    python -m wbpose.bench sim worlds=[1024,4096] steps=200 device=cuda decimation=4 robot=alma
    python -m wbpose.bench env task=pose_tracking_flat worlds=4096 backend=mujoco
    python -m wbpose.bench ppo task=pose_tracking worlds=1024 iterations=2 device=cpu backend=mujoco
    python -m wbpose.bench ppo agent.algorithm.num_mini_batches=2      (a variant of the agent config)
    python -m wbpose.bench env task=pose_tracking worlds=4096 env.scene.terrain.geometry=primitives
    python -m wbpose.bench all markdown=bench.md
    python -m wbpose.bench profile task=pose_tracking_flat worlds=4096 steps=30

``worlds`` and ``task`` take one value or a list (``worlds=[1024,4096]``); ``device`` is cuda,
cuda:<i> or cpu (default: CUDA when available); ``markdown=<file>`` also writes the tables as
Markdown; ``backend`` is warp (mujoco_warp) or mujoco (C MuJoCo on the host's threads, CPU only).

``sim``: physics steps/s of the ALMA model on a plane on the current device, for several world
counts (default 1024, 4096, 8192 on CUDA, 64 on CPU). Two columns: raw mujoco_warp
(``decimation`` calls of mjw.step captured in one graph on CUDA) and ``Simulation.step()`` (the
same plus the kinematics refresh the environment reads). A physics step is one world advanced
by one substep.

``env``: env steps/s of a task (random actions) next to physics-only policy steps/s of the same
model and substeps, measured in one process, and their ratio.

``ppo``: PPO iterations of a task (rsl_rl, the task's agent config, or a variant of it with
``agent.<key>=<value>`` keys): collection and learning time per iteration (``iterations``, after
one warm-up), total samples/s, and the GPU memory the process holds at its peak.
``bookkeeping=rsl_rl`` times the rollout with rsl_rl's own episode logger and NaN check, which
read the host at every step, in place of the runner's (``device``: read once an iteration).

``all``: sim, env and ppo in one run, every table in one ``markdown`` file.

``profile``: where the time of one env step goes: the step run eagerly under torch.profiler,
each phase (actions, physics, state, commands, terminations, rewards, resets, events,
observations) wrapped in a named range; prints the device time per phase and step and the
costliest kernels. The captured graph replays the same kernels without the launch overhead.

``env.<key>=<value>`` (env, ppo, profile): a variant of the task's env config, as train.py takes
it (``env.scene.terrain.geometry=primitives``: the terrain built from boxes, slope frustums and
smaller height fields instead of one height field); the tables name the variant.

``backend=mujoco`` (env, ppo, profile): the same with the physics stepped by C MuJoCo on the
host's threads (``env.sim.backend=mujoco``, CPU only), the figures to size CPU training by; the
env table's physics-only columns are then C MuJoCo's substeps too.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import mujoco_warp as mjw
import torch
import warp as wp

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError, closest
from wbpose.io import atomic_write_text, check_output_path
from wbpose.robots import get
from wbpose.sim import BACKENDS, SimCfg, make_simulation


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

        t_raw = _timed(_raw_physics(sim, decimation), steps, sim.device)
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


def _raw_physics(sim, decimation: int):
    """A callable advancing ``decimation`` raw mujoco_warp substeps (one graph on CUDA); on the
    mujoco backend, C MuJoCo's substeps (with the kinematics refresh it always does)."""
    if sim._host is not None:
        return lambda: sim._host.step(decimation, sim.cfg.timestep)
    def raw():
        for _ in range(decimation):
            mjw.step(sim.model, sim.data)

    if not sim.use_graph:
        def plain():
            with wp.ScopedDevice(sim.device):
                raw()
        return plain
    with wp.ScopedDevice(sim.device):
        raw()
        with wp.ScopedCapture() as cap:
            raw()
    graph = cap.graph
    return lambda: wp.capture_launch(graph)


_PHYSICS_STATE = ("qpos", "qvel", "ctrl", "act", "qacc_warmstart", "xfrc_applied", "time")


def _snapshot(sim) -> dict[str, torch.Tensor]:
    return {k: sim.view(k).clone() for k in _PHYSICS_STATE}


def _restore(sim, snap: dict[str, torch.Tensor]) -> None:
    for k, v in snap.items():
        sim.view(k).copy_(v)


def _training_env(task, num_envs: int, device: str, backend: str = "warp", env_overrides: dict | None = None):
    """The task's env with ``num_envs`` worlds on ``device``, in training mode (noise on);
    ``env_overrides``: dotted keys of the env config (``scene.terrain.geometry``...)."""
    from wbpose.apps.common import configure
    from wbpose.envs import ManagerBasedRLEnv

    cfg = task.env_cfg()
    configure(cfg, task.agent_cfg(), {f"env.{k}": v for k, v in (env_overrides or {}).items()})
    cfg.scene.num_envs = num_envs
    cfg.device = device
    cfg.sim.backend = backend
    env = ManagerBasedRLEnv(cfg)
    env.set_training(True)
    return env


def bench_env(task_name: str, worlds: list[int], steps: int, device: str, chunk: int = 24,
              backend: str = "warp", env_overrides: dict | None = None) -> list[dict]:
    """Env steps/s against physics-only steps/s measured on the same states.

    Physics cost depends on the state (contacts, constraint rows). So the steps are timed in
    chunks: ``chunk`` env steps, then the same chunk replayed as raw physics from the chunk's
    start state with the PD targets the env applied, then the env's state put back. The second
    reference, "standing", is physics from the env's reset states with targets at q_def.
    """
    from wbpose import tasks

    task = tasks.get(task_name)
    rows = []
    for n in worlds:
        env = _training_env(task, n, device, backend, env_overrides)
        sim, dev, am = env.sim, env.sim.device, env.action_manager
        gen = torch.Generator(device=env.device).manual_seed(0)
        actions = [2.0 * torch.rand(n, env.num_actions, device=env.device, generator=gen) - 1.0 for _ in range(8)]
        targets = []
        for a in actions:
            t = am.default_targets.expand(n, -1).clone()
            t[:, am.joint_ids] = torch.clamp(a, am.clip_lo, am.clip_hi) * am.scale + am.offset
            targets.append(t)
        physics = _raw_physics(sim, sim.cfg.decimation)
        for i in range(8):  # warm-up: the env captures its step graph after a few eager steps
            env.step(actions[i])
        t_env = t_same = 0.0
        done = 0
        while done < steps:
            m = min(chunk, steps - done)
            start = _snapshot(sim)
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            for i in range(m):
                env.step(actions[(done + i) % 8])
            wp.synchronize_device(dev)
            t_env += time.perf_counter() - t0
            end = _snapshot(sim)
            _restore(sim, start)
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            for i in range(m):
                sim.ctrl.copy_(targets[(done + i) % 8])
                physics()
            wp.synchronize_device(dev)
            t_same += time.perf_counter() - t0
            _restore(sim, end)
            done += m
        env._reset(torch.ones(n, dtype=torch.bool, device=env.device), episode_ended=False)
        t_standing = _timed(physics, steps, dev)
        rows.append({
            "task": task_name, "worlds": n, "device": _device_name(dev, backend),
            "env_steps_per_s": n * steps / t_env,
            "physics_same_steps_per_s": n * steps / t_same,
            "physics_standing_steps_per_s": n * steps / t_standing,
            "ratio_same": t_same / t_env,
            "ratio_standing": t_standing / t_env,
            "overhead_same": 1.0 - t_same / t_env,
            "unstable_worlds": int(env.unstable_count),
            "env": _variant(env_overrides),
        })
        del env
    return rows


PROFILED_PHASES = {
    "action_manager": ("process",), "sim": ("step", "reset"), "state": ("update",),
    "command_manager": ("update", "resample"), "termination_manager": ("compute",),
    "reward_manager": ("compute",), "curriculum_manager": ("compute",), "event_manager": ("apply",),
    "observation_manager": ("compute",),
}


def _wrap_in_ranges(env) -> None:
    """Wrap the step's phases (PROFILED_PHASES) of this env instance in profiler ranges."""
    from torch.profiler import record_function

    def wrapped(label, fn):
        def call(*args, **kwargs):
            with record_function(label):
                return fn(*args, **kwargs)
        return call

    for owner, methods in PROFILED_PHASES.items():
        obj = getattr(env, owner)
        for m in methods:
            setattr(obj, m, wrapped(f"{owner}.{m}", getattr(obj, m)))


def bench_profile(task_name: str, num_envs: int, steps: int, device: str, top: int = 15,
                  backend: str = "warp", env_overrides: dict | None = None) -> str:
    """Device time per step of each phase of the eager env step, and the costliest kernels."""
    from torch.profiler import ProfilerActivity, profile

    from wbpose import tasks

    env = _training_env(tasks.get(task_name), num_envs, device, backend, env_overrides)
    env._graph_wanted = False  # profile the eager step: the graph hides the phases
    _wrap_in_ranges(env)
    act = lambda: torch.rand(num_envs, env.num_actions, device=device) * 2 - 1  # noqa: E731
    for _ in range(5):
        env.step(act())
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.startswith("cuda") else [])
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    with profile(activities=activities) as prof:
        for _ in range(steps):
            env.step(act())
        wp.synchronize_device(device)
    wall = (time.perf_counter() - t0) / steps
    events = prof.key_averages()
    dev = lambda e: getattr(e, "device_time_total", 0.0) or getattr(e, "cuda_time_total", 0.0)  # noqa: E731
    cpu = lambda e: e.cpu_time_total  # noqa: E731
    names = {f"{o}.{m}" for o, ms in PROFILED_PHASES.items() for m in ms}
    phases = [e for e in events if e.key in names]
    kernels = sorted((e for e in events if e.key not in names and e.device_type is not None
                      and "cuda" in str(e.device_type).lower()), key=dev, reverse=True)
    lines = [f"# profile: {task_name}, {num_envs} envs, {steps} eager steps, {_device_name(device, backend)}; "
             f"wall {wall * 1e3:.2f} ms per eager step (profiler on)",
             "device ms of a phase: its span on the GPU, launch gaps included (eager); host ms: Python + launches",
             f"{'phase':<36}{'calls/step':>11}{'device ms/step':>16}{'host ms/step':>14}"]
    for e in sorted(phases, key=dev, reverse=True):
        lines.append(f"{e.key:<36}{e.count / steps:>11.1f}{dev(e) / 1e3 / steps:>16.3f}{cpu(e) / 1e3 / steps:>14.3f}")
    if kernels:
        lines.append(f"{'kernel':<70}{'calls/step':>11}{'device ms/step':>16}")
        for e in kernels[:top]:
            lines.append(f"{e.key[:69]:<70}{e.count / steps:>11.1f}{dev(e) / 1e3 / steps:>16.3f}")
        total = sum(dev(e) for e in kernels) / 1e3 / steps
        lines.append(f"{'all kernels':<70}{sum(e.count for e in kernels) / steps:>11.1f}{total:>16.3f}")
    return "\n".join(lines)


def format_env_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["task", "worlds", "env steps/s", "physics-only (same states)", "env / physics", "overhead",
            "physics-only (standing)", "env / physics", "unstable", "device"]
    body = [[r["task"], f"{r['worlds']}", _si(r["env_steps_per_s"]), _si(r["physics_same_steps_per_s"]),
             f"{100 * r['ratio_same']:.0f} %", f"{100 * r['overhead_same']:.0f} %",
             _si(r["physics_standing_steps_per_s"]), f"{100 * r['ratio_standing']:.0f} %",
             f"{r['unstable_worlds']}", r["device"]] for r in rows]
    _name_variants(head, body, rows, "env")
    return _table(head, body, markdown)


def _variant(overrides: dict | None) -> str:
    return " ".join(f"{k}={v}" for k, v in (overrides or {}).items()) or "defaults"


def _name_variants(head: list[str], body: list[list[str]], rows: list[dict], key: str,
                   default: str = "defaults") -> None:
    """A column naming each row's config variant, where a row has one."""
    if any(r.get(key, default) != default for r in rows):
        head.append(key)
        for row, r in zip(body, rows):
            row.append(r.get(key, default))


class _NullWriter:
    """Lets rsl_rl's logger do its per-step bookkeeping (as in training) without writing."""

    def add_scalar(self, *args, **kwargs) -> None:
        pass


def _gpu_used_gib(device: str) -> float:
    """Memory the device has in use (this process's torch and Warp pools and its context)."""
    free, total = torch.cuda.mem_get_info(torch.device(device))
    return (total - free) / 2**30


class _HostCheck:
    """rsl_rl's NaN check as its runner calls it: four host reads a step."""

    def step(self, obs, rewards, dones) -> None:
        from rsl_rl.utils import check_nan

        check_nan(obs, rewards, dones)

    def raise_if_not_finite(self) -> None:
        pass


BOOKKEEPING = ("device", "rsl_rl")


def bench_ppo(task_name: str, worlds: list[int], iterations: int, device: str,
              agent_overrides: dict | None = None, backend: str = "warp",
              env_overrides: dict | None = None, bookkeeping: str = "device") -> list[dict]:
    """``agent_overrides``: dotted keys of the agent config (``algorithm.num_mini_batches``...)
    to time a variant of the task's PPO settings. ``bookkeeping``: ``device``, the rollout as
    ``wbpose.rl.Runner`` runs it (the episode log and the NaN check kept on the device, read once
    an iteration); ``rsl_rl``, with rsl_rl's own Logger and ``check_nan``, which read the host at
    every step: the cost of those reads."""
    from rsl_rl.utils.logger import Logger

    from wbpose import tasks
    from wbpose.config import apply_overrides
    from wbpose.envs.rsl_rl import RslRlVecEnv
    from wbpose.rl import FiniteCheck, Runner, replace_logger, rollout_step

    task = tasks.get(task_name)
    rows = []
    for n in worlds:
        agent = task.agent_cfg()
        apply_overrides({"agent": agent}, {f"agent.{k.removeprefix('agent.')}": v
                                           for k, v in (agent_overrides or {}).items()})
        env = _training_env(task, n, device, backend, env_overrides)
        vec = RslRlVecEnv(env)
        runner = Runner(vec, agent.to_rsl_rl(), log_dir=None, device=str(env.device))
        if bookkeeping == "rsl_rl":
            replace_logger(runner, Logger)
        runner.logger.writer = _NullWriter()
        alg, dev = runner.alg, env.sim.device
        obs = vec.get_observations().to(str(env.device))
        alg.train_mode()
        collect, learn, peak = [], [], 0.0
        finite = (FiniteCheck() if bookkeeping == "device" else _HostCheck()) if agent.check_for_nan else None
        for it in range(iterations + 1):  # the first iteration warms up (and captures the step)
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            with torch.inference_mode():
                for _ in range(agent.num_steps_per_env):
                    obs = rollout_step(runner, obs, finite)
                alg.compute_returns(obs)
            wp.synchronize_device(dev)
            t1 = time.perf_counter()
            if finite is not None:
                finite.raise_if_not_finite()
            alg.update()
            wp.synchronize_device(dev)
            t2 = time.perf_counter()
            if bookkeeping == "device":
                runner.logger.flush()  # the episodes' figures, moved to the host at the log as in training
            if dev.startswith("cuda"):
                peak = max(peak, _gpu_used_gib(dev))
            if it > 0:
                collect.append(t1 - t0)
                learn.append(t2 - t1)
        c, l = sum(collect) / len(collect), sum(learn) / len(learn)
        rows.append({"task": task_name, "worlds": n, "device": _device_name(dev, backend), "collect_s": c, "learn_s": l,
                     "samples_per_s": n * agent.num_steps_per_env / (c + l),
                     "gpu_used_gib": peak if dev.startswith("cuda") else None,
                     "steps_per_env": agent.num_steps_per_env,
                     "agent": _variant(agent_overrides), "env": _variant(env_overrides),
                     "bookkeeping": bookkeeping})
        del runner, vec, env
        if dev.startswith("cuda"):
            torch.cuda.empty_cache()
    return rows


def format_ppo_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["task", "worlds", "collection s/it", "learning s/it", "samples/s", "GPU memory used (GiB)", "device"]
    body = [[r["task"], f"{r['worlds']}", f"{r['collect_s']:.3f}", f"{r['learn_s']:.3f}", _si(r["samples_per_s"]),
             "-" if r["gpu_used_gib"] is None else f"{r['gpu_used_gib']:.1f}", r["device"]] for r in rows]
    _name_variants(head, body, rows, "agent")
    _name_variants(head, body, rows, "env")
    _name_variants(head, body, rows, "bookkeeping", default="device")
    return _table(head, body, markdown)


def _device_name(device: str, backend: str = "warp") -> str:
    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    physics = ", C MuJoCo physics" if backend == "mujoco" else ""
    return f"cpu ({torch.get_num_threads()} threads{physics})"


def _si(x: float) -> str:
    return f"{x / 1e6:.2f}M" if x >= 1e6 else f"{x / 1e3:.1f}k"


def format_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["worlds", "physics steps/s (raw mjw)", "physics steps/s (Simulation.step)",
            "policy steps/s", "unstable", "device"]
    body = [[f"{r['worlds']}", _si(r["raw_steps_per_s"]), _si(r["sim_steps_per_s"]),
             _si(r["policy_steps_per_s"]), f"{r['unstable_worlds']}", r["device"]] for r in rows]
    return _table(head, body, markdown)


def _table(head: list[str], body: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*b) for b in body])


BOTH_TASKS = ["pose_tracking_flat", "pose_tracking"]
# each benchmark's keys and defaults; None: chosen by the device (worlds, steps, iterations), or
# both tasks
COMMANDS: dict[str, dict[str, Any]] = {
    "sim": {"worlds": None, "steps": None, "device": "", "decimation": 4, "robot": "alma", "markdown": ""},
    "env": {"task": None, "worlds": None, "steps": None, "device": "", "markdown": "", "backend": "warp"},
    "ppo": {"task": None, "worlds": None, "iterations": None, "device": "", "markdown": "", "backend": "warp",
            "bookkeeping": "device"},
    "all": {"worlds": None, "device": "", "markdown": ""},
    "profile": {"task": "pose_tracking_flat", "worlds": None, "steps": None, "device": "", "backend": "warp"},
}
ONE_VALUE = {"profile": ("task", "worlds")}  # keys that take one value there, not a list


def _counts(key: str, value: Any, many: bool) -> list[int] | int | None:
    """A count (``worlds=4096``) or, where ``many``, a list of counts (``worlds=[1024,4096]``),
    each >= 1; None where not given."""
    if value is None:
        return None
    values = value if isinstance(value, list) and many else [value]
    if not values or any(not isinstance(v, int) or isinstance(v, bool) for v in values):
        what = "a count or a list of counts" if many else "a count"
        raise ConfigError(f"{key}: expected {what}, got {value!r}")
    if any(v < 1 for v in values):
        raise ConfigError(f"{key} must be >= 1")
    return values if many else values[0]


def _names(key: str, value: Any, many: bool) -> list[str] | str:
    values = value if isinstance(value, list) and many else [value]
    if not values or any(not isinstance(v, str) or not v for v in values):
        raise ConfigError(f"{key}: expected {'a name or a list of names' if many else 'a name'}, got {value!r}")
    return values if many else values[0]


def parse_arguments(argv: list[str]) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """(benchmark, its arguments, agent overrides) from ``<benchmark> key=value ...``: unknown
    keys, mistyped values, tasks, robot and the Markdown file are checked before anything is
    built or timed. Agent overrides (``agent.<key>=``, ppo alone) come back without ``agent.``;
    env overrides (``env.<key>=``, the benchmarks of a task) as ``args["env"]``, without ``env.``."""
    from wbpose.apps.common import check_robot, configure, load_task

    if not argv:
        raise ConfigError(f"name a benchmark: {', '.join(COMMANDS)} (python -m wbpose.bench <benchmark> key=value ...)")
    if argv[0] not in COMMANDS:
        raise ConfigError(f"unknown benchmark {argv[0]!r}{closest(argv[0], list(COMMANDS))} "
                          f"(benchmarks: {', '.join(COMMANDS)})")
    command, defaults = argv[0], COMMANDS[argv[0]]
    agent: dict[str, Any] = {}
    env: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for key, value in parse_overrides(argv[1:]).items():
        if key in ("env.sim.backend", "env.device", "env.scene.num_envs"):  # each row sets these itself
            short = {"env.sim.backend": "backend", "env.device": "device", "env.scene.num_envs": "worlds"}[key]
            raise ConfigError(f"{key}: the benchmark sets it for every row; give {short}= instead")
        if command == "ppo" and key.startswith("agent."):
            agent[key.removeprefix("agent.")] = value
        elif "task" in defaults and key.startswith("env."):
            env[key.removeprefix("env.")] = value
        else:
            rest[key] = value
    try:
        args = resolve(rest, defaults)
    except ConfigError as exc:
        raise ConfigError(f"{exc}; and agent.<key>=<value> for the agent config" if command == "ppo" else exc) from None
    single = ONE_VALUE.get(command, ())
    args["worlds"] = _counts("worlds", args["worlds"], "worlds" not in single)
    for key in ("steps", "iterations", "decimation"):
        if key in args:
            args[key] = _counts(key, args[key], False)
    if "task" in args:
        args["task"] = BOTH_TASKS if args["task"] is None else _names("task", args["task"], "task" not in single)
        for name in [args["task"]] if isinstance(args["task"], str) else args["task"]:
            task = load_task(name)
            # the variants' keys and values, before any env is built
            if agent or env:
                configure(task.env_cfg(), task.agent_cfg(), {**{f"agent.{k}": v for k, v in agent.items()},
                                                             **{f"env.{k}": v for k, v in env.items()}})
        args["env"] = env
    if "robot" in args:
        check_robot(args["robot"], "robot")
    if args.get("backend", "warp") not in BACKENDS:
        raise ConfigError(f"backend: unknown physics backend {args['backend']!r}; choose from {', '.join(BACKENDS)}")
    if args.get("bookkeeping", "device") not in BOOKKEEPING:
        raise ConfigError(f"bookkeeping: expected one of {', '.join(BOOKKEEPING)}, got {args['bookkeeping']!r}")
    if args.get("markdown"):
        check_output_path(args["markdown"], "markdown")
    return command, args, agent


def main(argv: list[str]) -> int:
    command, args, agent_overrides = parse_arguments(argv)
    backend = args.get("backend", "warp")
    from wbpose.sim import resolve_device

    try:
        device = resolve_device(args["device"] or ("cpu" if backend == "mujoco" else None))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if backend == "mujoco" and device != "cpu":
        raise ConfigError(f"backend=mujoco steps C MuJoCo on the host: it needs device=cpu, not {args['device']!r}")
    cuda = device.startswith("cuda")
    markdown = args.get("markdown", "")
    if command in ("ppo", "all"):
        sections = []
        worlds = args["worlds"] or ([1024, 4096, 8192] if cuda else [64])
        if command == "all":
            steps = 200 if cuda else 20
            sim_rows = bench_sim(worlds, steps, device, 4, "alma")
            env_rows = [r for t in BOTH_TASKS for r in bench_env(t, worlds, steps, device)]
            sections += [("physics", format_table, sim_rows), ("env", format_env_table, env_rows)]
        tasks_ = args.get("task", BOTH_TASKS)
        iterations = args.get("iterations") or (5 if cuda else 1)
        ppo_rows = [r for t in tasks_ for r in bench_ppo(t, worlds, iterations, device, agent_overrides, backend,
                                                          args.get("env"), args.get("bookkeeping", "device"))]
        sections.append(("ppo", format_ppo_table, ppo_rows))
        for title, fmt, rows in sections:
            print(f"# {title}  (python -m wbpose.bench {command}, {_device_name(device, backend)})")
            print(fmt(rows))
        if markdown:
            atomic_write_text(markdown, "".join(f"### {title}\n\n{fmt(rows, markdown=True)}\n\n"
                                                for title, fmt, rows in sections))
        return 0
    if command == "profile":
        print(bench_profile(args["task"], args["worlds"] or (4096 if cuda else 64), args["steps"] or (50 if cuda else 5),
                            device, backend=backend, env_overrides=args["env"]))
        return 0
    if command == "env":
        worlds = args["worlds"] or ([1024, 4096] if cuda else [64])
        steps = args["steps"] or (200 if cuda else 20)
        rows = [r for t in args["task"] for r in bench_env(t, worlds, steps, device, backend=backend,
                                                           env_overrides=args["env"])]
        print(f"# python -m wbpose.bench env  ({steps} steps per row, random actions)")
        print(format_env_table(rows))
        if markdown:
            atomic_write_text(markdown, format_env_table(rows, markdown=True) + "\n")
        return 0
    worlds = args["worlds"] or ([1024, 4096, 8192] if cuda else [64])
    steps = args["steps"] or (200 if cuda else 20)
    rows = bench_sim(worlds, steps, device, args["decimation"], args["robot"])
    print(f"# python -m wbpose.bench sim  (robot {args['robot']}, decimation {args['decimation']}, "
          f"{steps} policy steps per row, dt {SimCfg.timestep})")
    print(format_table(rows))
    if markdown:
        atomic_write_text(markdown, format_table(rows, markdown=True) + "\n")
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
