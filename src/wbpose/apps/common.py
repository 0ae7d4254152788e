"""What train and play share: resolving a task's configs from the command line, and refusing
what cannot run before anything is built (values out of their fields' bounds, more worlds than
the memory holds)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from wbpose.cli import check_argument
from wbpose.config import Bound, apply_overrides, check_bounds, check_value, flatten, path_bound
from wbpose.errors import ConfigError, closest
from wbpose.io import load_yaml

# top-level keys and where they land in the configs
SHORTCUTS = {
    "num_envs": ("env.scene.num_envs",),
    "seed": ("env.seed", "agent.seed"),
    "device": ("env.device",),
    "max_iterations": ("agent.max_iterations",),
    "backend": ("env.sim.backend",),
}
STRING_SHORTCUTS = ("device", "backend")


def load_task(name: Any):
    from wbpose import tasks

    if name is None or name == "":
        raise ConfigError(f"task= is required (registered tasks: {', '.join(tasks.names()) or 'none yet'})")
    try:
        return tasks.get(str(name))
    except KeyError as exc:
        raise ConfigError(exc.args[0]) from None


def check_robot(name: Any, key: str) -> None:
    """ConfigError unless ``name`` is a registered robot (``key``: where the name came from)."""
    from wbpose import robots

    names = robots.available()
    if name not in names:
        raise ConfigError(f"{key}: unknown robot {name!r}{closest(str(name), names)} (available: {', '.join(names)})")


def check_joint_names(env_cfg: Any, prefix: str) -> None:
    """ConfigError for the first joint name or pattern that matches none of the robot's joints,
    in an action term's ``joint_names`` or a term keyword marked ``JOINTS`` (``wbpose.config``):
    named by its key, before the simulation is built and the reset states settle."""
    from wbpose import robots
    from wbpose.config import joint_name_params, terms_of
    from wbpose.managers.base import resolve_joints

    joints = list(robots.get(env_cfg.scene.robot).joint_names)
    given = [(f"{prefix}.actions.{name}.joint_names", term.joint_names) for name, term in env_cfg.actions.items()]
    for key, term in terms_of(env_cfg, prefix):
        if callable(term.func):
            given += [(f"{key}.params.{p}", term.params[p]) for p in joint_name_params(term.func) if p in term.params]
    for key, names in given:
        resolve_joints(joints, [str(n) for n in names or ()], key)


def check_command_names(env_cfg: Any, prefix: str) -> None:
    """ConfigError for a term keyword marked ``COMMAND`` (``wbpose.config``) that names a command
    term the config lacks, by its key, before the simulation is built."""
    from wbpose.config import command_name_params, param_default, terms_of

    commands = [name for name, term in env_cfg.commands.items() if term is not None]
    for key, term in terms_of(env_cfg, prefix):
        if not callable(term.func):
            continue
        for p in command_name_params(term.func):
            name = term.params.get(p, param_default(term.func, p))
            if name is not None and name not in commands:
                raise ConfigError(f"{key}.params.{p}: no command term {name!r}{closest(str(name), commands)} "
                                  f"(env.commands: {', '.join(commands) or 'none'})")


def config_file_overrides(path: str) -> dict[str, Any]:
    """Dotted overrides from ``config=``: a run's params/ folder, env.yaml, agent.yaml, or a
    file with top-level ``env:`` and/or ``agent:`` sections."""
    p = Path(path)
    files = [p / "env.yaml", p / "agent.yaml"] if p.is_dir() else [p]
    if p.is_dir() and not any(f.is_file() for f in files):
        raise ConfigError(f"config={p}: a folder without env.yaml or agent.yaml (a run's params/ folder has them)")
    out: dict[str, Any] = {}
    for f in files:
        if p.is_dir() and not f.is_file():
            continue
        data = load_yaml(f)
        if not isinstance(data, dict):
            raise ConfigError(f"{f}: expected a mapping at the top level")
        if set(data) <= {"env", "agent"}:
            out.update(flatten(data))
        elif f.stem in ("env", "agent"):
            out.update(flatten({f.stem: data}))
        else:
            raise ConfigError(f"{f}: top-level keys must be 'env' and/or 'agent' (or name the file env.yaml / agent.yaml)")
    return out


def _is_dotted(key: str) -> bool:
    """env.<...> / agent.<...>, or with a leading + (may add a term: wbpose.config)."""
    return "." in key and key.lstrip("+").split(".", 1)[0] in ("env", "agent")


def _check_device(device: str) -> None:
    from wbpose.sim import init_warp, resolve_device

    init_warp(for_cpu=device == "cpu")
    try:
        name = resolve_device(device)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check_torch_cuda(name)


def _check_torch_cuda(device: str) -> None:
    """Warp has its own CUDA runtime, so it can find a GPU that torch cannot use (torch's CPU
    wheel, or a driver older than torch's CUDA build needs): refused now, not at the first
    tensor the env puts on the device."""
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"device {device}: Warp finds a CUDA GPU but torch {torch.__version__} cannot use it "
                              f"(a CPU build, or a driver too old for its CUDA); install torch's CUDA build "
                              f"(README, Installation) or pass device=cpu")


def note_cpu_fallback(env_cfg) -> None:
    """Where no device was asked for (device=, env.device) and no CUDA GPU is found, one line on
    stderr says that the run falls back to the CPU, which is slower by orders of magnitude for a
    training run: a missing driver or a CPU-only machine is seen at once. Anything else the
    device check has refused already; device=cpu chooses the CPU and prints nothing."""
    if env_cfg.device:
        return
    import sys

    from wbpose.sim import resolve_device

    device = resolve_device(None)
    if device == "cpu":
        print("note: no CUDA GPU found, running on the CPU (device=cpu chooses it without this note)", file=sys.stderr)
    else:
        _check_torch_cuda(device)


def _check_sim(env_cfg) -> None:
    """env.sim's settings the Simulation would refuse, as CLI errors: known contact options, a
    known broadphase and a known physics backend (the host one, mujoco, runs on the CPU, which it picks when no device
    is given)."""
    from wbpose.sim import BACKENDS, BROADPHASES
    from wbpose.contacts import check_contact_options

    try:
        check_contact_options(env_cfg.sim.cone, env_cfg.sim.impratio)
    except ValueError as exc:
        raise ConfigError(f"env.sim: {exc}") from None
    if env_cfg.sim.broadphase not in BROADPHASES:
        raise ConfigError(f"env.sim.broadphase: unknown broadphase {env_cfg.sim.broadphase!r}; choose from "
                          f"{', '.join(BROADPHASES)}")
    backend = env_cfg.sim.backend
    if backend not in BACKENDS:
        raise ConfigError(f"env.sim.backend: unknown physics backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if backend == "mujoco":
        if env_cfg.device and env_cfg.device != "cpu":
            raise ConfigError(f"env.sim.backend=mujoco steps C MuJoCo on the host: it needs device=cpu, not {env_cfg.device!r}")
        env_cfg.device = "cpu"


def shortcut_bound(key: str) -> Bound | None:
    """The bound of the config field a shortcut sets (num_envs: env.scene.num_envs), so that
    ``num_envs=0`` is named as typed."""
    from wbpose.agents import AgentCfg
    from wbpose.envs.env_cfg import EnvCfg

    for target in SHORTCUTS[key]:
        root, _, rest = target.partition(".")
        bound = path_bound(EnvCfg if root == "env" else AgentCfg, rest)
        if bound is not None:
            return bound
    return None


def check_arguments(overrides: dict[str, Any], extra: dict[str, Any], bounds: dict[str, Bound] | None = None) -> None:
    """Reject unknown top-level keys, mistyped values of the script's own keys, values out of
    their key's bound (``bounds``, beside the script's ``extra``; a shortcut has its field's) and
    unknown devices before anything is loaded (dotted keys are checked against the configs later)."""
    valid = sorted([*extra, *SHORTCUTS, "task", "config", "env.<...>", "agent.<...>"])
    for key, value in overrides.items():
        if key in extra:
            check_argument(key, check_value(key, value, extra[key]), (bounds or {}).get(key))
        elif key in SHORTCUTS:
            check_argument(key, check_value(key, value, "" if key in STRING_SHORTCUTS else 0), shortcut_bound(key))
        elif not (key in ("task", "config") or _is_dotted(key)):
            raise ConfigError(f"unknown argument {key!r}{closest(key, valid)} (valid: {', '.join(valid)})")
    if overrides.get("device"):
        _check_device(str(overrides["device"]))


def build_configs(task, overrides: dict[str, Any], extra: dict[str, Any], bounds: dict[str, Bound] | None = None):
    """The task's env and agent configs with ``config=``, shortcuts and dotted keys applied,
    every value within its field's bound (``wbpose.config.check_bounds``).

    ``extra`` are the script's own top-level keys with their defaults (``bounds``: theirs);
    anything else must be a shortcut or start with ``env.`` / ``agent.``.
    """
    check_arguments(overrides, extra, bounds)
    env_cfg, agent_cfg = task.env_cfg(), task.agent_cfg()
    own = dict(extra)
    dotted: dict[str, Any] = {}
    if overrides.get("config"):
        # "+": a run's file may hold terms the task lacks (added on its command line)
        dotted.update({"+" + k: v for k, v in config_file_overrides(str(overrides["config"])).items()})
    by_shortcut: dict[str, str] = {}
    for key, value in overrides.items():
        if key in own:
            own[key] = check_value(key, value, extra[key])
        elif key in SHORTCUTS:
            for target in SHORTCUTS[key]:
                dotted[target] = value
                by_shortcut[target] = key
    for key, value in overrides.items():
        if key not in own and key not in SHORTCUTS and _is_dotted(key):
            if key in by_shortcut:  # which of the two was meant is a guess either way
                raise ConfigError(f"{by_shortcut[key]}= and {key}= set the same field: pass one of them")
            dotted[key] = value
    configure(env_cfg, agent_cfg, dotted)
    if env_cfg.device:  # also when it came from a config file, or backend=mujoco set it
        _check_device(env_cfg.device)
    return env_cfg, agent_cfg, own


def configure(env_cfg, agent_cfg, dotted: dict[str, Any]) -> None:
    """``env.``/``agent.`` keys applied to a task's configs (in place), the env's terms adapted to
    its command, and both checked as ConfigErrors: what every command does with its overrides."""
    apply_overrides({"env": env_cfg, "agent": agent_cfg}, dotted)
    from wbpose.envs.env_cfg import adapt_to_commands

    try:
        adapt_to_commands(env_cfg)
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"env.commands: {exc}") from None
    check_bounds({"agent": agent_cfg})
    check_env_cfg(env_cfg)
    check_obs_groups(env_cfg, agent_cfg)


def check_obs_groups(env_cfg, agent_cfg) -> None:
    """ConfigError for an observation group that ``agent.obs_groups`` names and the env lacks (a
    group renamed in the env config, not in the agent's): rsl_rl would refuse it only once the env
    is built and the runner made."""
    groups = [name for name, group in env_cfg.observations.items() if group is not None]
    for role, names in agent_cfg.obs_groups.items():
        if not names:
            raise ConfigError(f"agent.obs_groups.{role} is empty: name one or more of the env's observation groups "
                              f"(env.observations: {', '.join(groups) or 'none'})")
        for name in names:
            if name not in groups:
                raise ConfigError(f"agent.obs_groups.{role}: the env has no observation group {name!r}"
                                  f"{closest(str(name), groups)} (env.observations: {', '.join(groups) or 'none'})")


def check_env_cfg(env_cfg) -> None:
    """What of a resolved env config the env would refuse only once built, as ConfigErrors
    named by their ``env.`` keys: the bounds, the robot, its joint names, the sim's options."""
    check_bounds({"env": env_cfg})
    check_robot(env_cfg.scene.robot, "env.scene.robot")
    check_joint_names(env_cfg, "env")
    check_command_names(env_cfg, "env")
    _check_sim(env_cfg)



def config_yaml(env_cfg, agent_cfg) -> str:
    """The resolved configs as one YAML document with top-level ``env:`` and ``agent:`` sections:
    each as a run's params/env.yaml and agent.yaml hold it, and a file ``config=`` reads back."""
    import yaml

    from wbpose.config import to_dict

    return yaml.safe_dump({"env": to_dict(env_cfg), "agent": to_dict(agent_cfg)}, sort_keys=False)


def _task_line(spec) -> str:
    """A task's description, else the first line of its env config's own docstring (a dataclass
    without one gets its signature as __doc__, which says nothing)."""
    if spec.description:
        return spec.description
    doc = getattr(spec.env_cfg, "__doc__", None) or ""
    if doc.startswith(f"{getattr(spec.env_cfg, '__name__', '')}("):
        return ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def tasks_help() -> str:
    """The registered tasks, one line each: what ``--help`` of train.py and play.py ends with."""
    from wbpose import tasks

    names = tasks.names()
    if not names:
        return "Tasks (task=): none registered"
    width = max(len(n) for n in names)
    lines = [f"    {name:<{width}}  {_task_line(tasks.get(name))}".rstrip() for name in names]
    return "Tasks (task=):\n" + "\n".join(lines)

# What a world of the pose-tracking env (ALMA, default contact and constraint sizes) takes: RSS
# growth of a process that built pose_tracking_flat on the CPU and stepped it, 8 -> 264 -> 520
# worlds, was 68 kB per world on 227 MB (Warp 1.20, mujoco_warp; measured once). Rounded up to
# 150 kB, which covers training's rollout storage too (~20 kB per world at 24 steps).
# CUDA is charged the same (not measured there: the Data arrays have the same sizes).
WORLD_BYTES = 150_000
BASE_BYTES = 300_000_000
"""The fixed part: model, terrain, managers and the kernels' modules."""
SIZED_BY = ("nconmax", "njmax")
"""SimCfg fields mujoco_warp sizes its per-world arrays by: WORLD_BYTES scales with their ratio
to the defaults where they are larger."""


def memory_needed(env_cfg) -> int:
    """A rough figure for the memory the env of ``env_cfg`` takes (bytes)."""
    from wbpose.sim import SimCfg

    scale = max([1.0] + [getattr(env_cfg.sim, k) / getattr(SimCfg, k) for k in SIZED_BY])
    return int(BASE_BYTES + env_cfg.scene.num_envs * WORLD_BYTES * scale)


def memory_available(device: str) -> int | None:
    """Free memory of ``device`` (bytes): MemAvailable of /proc/meminfo for the CPU,
    ``torch.cuda.mem_get_info`` for a GPU; None where it cannot be read."""
    if device.startswith("cuda"):
        import torch

        try:
            return int(torch.cuda.mem_get_info(torch.device(device))[0])
        except (RuntimeError, AssertionError):  # no CUDA here: the device check has said so
            return None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(env_cfg) -> None:
    """ConfigError ``num_envs=<n> needs about X GB, Y GB available`` where the worlds would not
    fit, before they are allocated (an allocation that large fails late, or swaps the host)."""
    from wbpose.sim import resolve_device

    device = resolve_device(env_cfg.device or None)
    need, free = memory_needed(env_cfg), memory_available(device)
    if free is not None and need > free:
        raise ConfigError(f"num_envs={env_cfg.scene.num_envs} needs about {need / 1e9:.1f} GB, "
                          f"{free / 1e9:.1f} GB available on {device}")


def for_evaluation(env_cfg):
    """``env_cfg`` as evaluations run it (in place): no curriculum (no robot moves between
    levels), and no event term whose function is marked ``TRAINING_ONLY`` (it acts on no
    evaluation episode; dropped, it draws no random numbers either, so that an evaluation's
    commands do not depend on what the training distribution holds). Returns it."""
    env_cfg.curriculum = {}
    env_cfg.events = {name: term for name, term in env_cfg.events.items()
                      if not getattr(getattr(term, "func", None), "TRAINING_ONLY", False)}
    return env_cfg


def make_env(env_cfg):
    """The environment of ``env_cfg``, after the memory check. A term that refuses its
    parameters raises ``TermConfigError``, a ConfigError: on the command line, one line and
    exit status 2."""
    from wbpose.envs import ManagerBasedRLEnv

    check_memory(env_cfg)
    return ManagerBasedRLEnv(env_cfg)
