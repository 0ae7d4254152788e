"""rsl_rl glue: the runner, runs on disk and their checkpoints, the actor's action std.

Runs live in ``<log_root>/<task>/<timestamp>/`` with ``model_<it>.pt`` checkpoints (written
atomically, with the env's curriculum state inside), ``params/env.yaml`` and ``agent.yaml``,
and TensorBoard events. Exporting a run's policy (``exported/``) is ``wbpose.export``'s job.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from wbpose.config import to_dict
from wbpose.errors import ConfigError
from wbpose.export import load_policy_metadata, load_torchscript, quiet_torchscript_deprecation
from wbpose.io import atomic_path, atomic_write_text, dump_yaml

_MODEL_RE = re.compile(r"model_(\d+)\.pt$")


class EpisodeLogger(Logger):
    """rsl_rl's Logger without its host reads in the rollout. rsl_rl's ``process_env_step`` moves
    each step's finished episodes' reward sums and lengths to the host (``nonzero``, ``.cpu()``),
    which stalls the host on the GPU 24 times an iteration, so that it cannot queue the next step
    while the GPU runs this one. Here each step keeps those sums on the device, and ``log`` moves
    the iteration's at once before rsl_rl's own ``log`` reads the buffers: the same episodes, in
    the same order (step by step, world by world), the same figures."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._pending: list[tuple[torch.Tensor, torch.Tensor]] = []
        """Per step since the last flush: the finished worlds and their figures."""

    def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        if self.writer is None:
            return
        if "episode" in extras:
            self.ep_extras.append(extras["episode"])
        elif "log" in extras:
            self.ep_extras.append(extras["log"])
        sums = [self.cur_reward_sum]
        if intrinsic_rewards is not None:
            self.cur_ereward_sum += rewards
            self.cur_ireward_sum += intrinsic_rewards
            self.cur_reward_sum += rewards + intrinsic_rewards
            sums += [self.cur_ereward_sum, self.cur_ireward_sum]
        else:
            self.cur_reward_sum += rewards
        self.cur_episode_length += 1
        done = (dones > 0).reshape(-1)
        self._pending.append((done, torch.stack([*sums, self.cur_episode_length])))
        for buf in (*sums, self.cur_episode_length):
            buf.masked_fill_(done, 0.0)

    def flush(self) -> None:
        """The finished episodes' figures since the last flush, into rsl_rl's buffers (one host read)."""
        pending = self._pending
        if not pending:
            return
        done = torch.stack([d for d, _ in pending]).cpu()
        values = torch.stack([v for _, v in pending]).cpu()  # (steps, figures, worlds)
        pending.clear()
        buffers = [self.rewbuffer]
        if values.shape[1] == 4:
            buffers += [self.erewbuffer, self.irewbuffer]
        buffers.append(self.lenbuffer)
        for t in range(done.shape[0]):
            for buf, row in zip(buffers, values[t]):
                buf.extend(row[done[t]].tolist())

    def log(self, *args, **kwargs) -> None:
        self.flush()
        super().log(*args, **kwargs)


class FiniteCheck:
    """rsl_rl's ``check_for_nan`` without its host reads in the rollout: rsl_rl's check reads the
    device four times a step; this one keeps, per observation group and for the rewards and
    dones, whether every value so far was finite, and ``raise_if_not_finite`` (before the update)
    reads that once per iteration and raises ValueError naming the first culprit, so a rollout
    with NaN or Inf values is never learned from."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.finite: torch.Tensor | None = None

    def step(self, obs, rewards: torch.Tensor, dones: torch.Tensor) -> None:
        tensors = [*obs.values(), rewards, dones]
        flags = torch.stack([torch.isfinite(t).all() for t in tensors])
        if self.finite is None:
            self.names, self.finite = [*obs.keys(), "rewards", "dones"], flags
        else:
            self.finite &= flags

    def raise_if_not_finite(self) -> None:
        if self.finite is None:
            return
        ok, self.finite = self.finite.cpu().tolist(), None
        bad = [name for name, good in zip(self.names, ok) if not good]
        if bad:
            what = f"the observation group {bad[0]!r}" if bad[0] not in ("rewards", "dones") else f"the {bad[0]}"
            raise ValueError(f"{what} returned by the environment in the last rollout contains NaN or Inf values; "
                             f"this usually indicates a bug in the environment's step() or reset()")


def rollout_step(runner: "Runner", obs, finite: FiniteCheck | None = None):
    """One step of the runner's rollout as its ``learn`` runs it: the action, the env step, the
    NaN check (``finite``, none: off), the storage and the logger's bookkeeping. For timing and
    probing the rollout outside ``learn`` (``bench ppo``, the GPU tests); returns the next
    observations."""
    actions = runner.alg.act(obs)
    obs, rewards, dones, extras = runner.env.step(actions)
    if finite is not None:
        finite.step(obs, rewards, dones)
    runner.alg.process_env_step(obs, rewards, dones, extras)
    runner.logger.process_env_step(rewards, dones, extras)
    return obs


def replace_logger(runner: OnPolicyRunner, cls: type[Logger]) -> None:
    """The runner's logger rebuilt as ``cls`` (rsl_rl's Logger or a subclass), with the same
    settings, before any step has been logged."""
    old = runner.logger
    runner.logger = cls(log_dir=old.log_dir, cfg=old.cfg, env_cfg=old.env_cfg, num_envs=old.num_envs,
                        is_distributed=runner.is_distributed, gpu_world_size=old.gpu_world_size,
                        gpu_global_rank=runner.gpu_global_rank, device=old.device)


class Runner(OnPolicyRunner):
    """OnPolicyRunner whose checkpoints are atomic and carry the env's own state, which follows
    the agent's exploration schedule (``wbpose.agents.ScheduleCfg``) by iteration, and whose
    logger reads the finished episodes once per iteration (``EpisodeLogger``)."""

    def __init__(self, *args, schedule: Any = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        replace_logger(self, EpisodeLogger)
        self.schedule = schedule
        self.train_time: list[dict] = []  # the loaded checkpoint's record, this process's segment appended on save
        self._first_iteration = self.current_learning_iteration
        self.startup = None
        """A ``wbpose.startup.StartupClock``: told when the first rollout and update end, then
        printed and written to ``<log_dir>/startup.json`` (rank 0)."""

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        # Each iteration's schedule applies before its first action is drawn (so the rollout, the
        # update and the log of that iteration all see it), whatever iteration a run resumes at.
        act, update, process = self.alg.act, self.alg.update, self.alg.process_env_step
        start, self.updates_done = self.current_learning_iteration, 0
        finite = FiniteCheck() if self.cfg.get("check_for_nan", True) else None
        scheduled = self.schedule is not None and self.schedule.start is not None
        due = {"schedule": scheduled}
        count = getattr(getattr(self.env, "env", None), "unstable_count", None)
        self._unstable_seen = 0 if count is None else int(count)

        def scheduled_act(obs):
            if due["schedule"]:
                self.apply_schedule(start + self.updates_done)
                due["schedule"] = False
            return act(obs)

        def checked_process(obs, rewards, dones, extras):
            finite.step(obs, rewards, dones)
            return process(obs, rewards, dones, extras)

        def counted_update():
            if finite is not None:
                finite.raise_if_not_finite()
            first = self.updates_done == 0 and self.startup is not None
            if first:
                self.startup.mark("first rollout")
            losses = update()
            self.updates_done += 1
            if first:
                self._report_startup()
            due["schedule"] = scheduled
            self._warn_if_unstable()
            return losses

        self.alg.act, self.alg.update = scheduled_act, counted_update
        if finite is not None:  # our check in place of rsl_rl's per-step one (params/agent.yaml keeps the setting)
            self.alg.process_env_step, self.cfg["check_for_nan"] = checked_process, False
        try:
            return super().learn(num_learning_iterations, init_at_random_ep_len)
        finally:
            del self.alg.act, self.alg.update
            if finite is not None:
                del self.alg.process_env_step
                self.cfg["check_for_nan"] = True

    def _report_startup(self) -> None:
        self.startup.mark("first update")
        record = self.startup.stop()
        if getattr(self, "gpu_global_rank", 0) == 0:
            print(self.startup.line(), flush=True)
            log_dir = getattr(self.logger, "log_dir", None)
            if log_dir:
                atomic_write_text(Path(log_dir) / "startup.json", json.dumps(record, indent=1) + "\n")

    def _warn_if_unstable(self) -> None:
        """A loud line when most of the last iteration's steps reset their world as unstable
        (the physics blowing up everywhere trains nothing, silently). One read of the env's
        device counter per iteration, after the update's own read."""
        env = getattr(self.env, "env", None)
        count = getattr(env, "unstable_count", None)
        if count is None:
            return
        total = int(count)
        new, self._unstable_seen = total - self._unstable_seen, total
        steps = self.cfg["num_steps_per_env"] * self.env.num_envs
        if new > steps / 2 and getattr(self, "gpu_global_rank", 0) == 0:
            print(f"WARNING: {new} of the last iteration's {steps} world steps were reset as unstable (joint or "
                  f"base speeds past env.sim.max_speed / max_base_speed): the physics is blowing up; check the "
                  f"time step, the gains and the actions' scale", flush=True)

    def apply_schedule(self, iteration: int) -> None:
        """The schedule's entropy bonus and std restart at ``iteration`` (on every rank alike)."""
        entropy, std = self.schedule.at(iteration)
        lead = getattr(self, "gpu_global_rank", 0) == 0
        if entropy is not None and entropy != self.alg.entropy_coef:
            setter = getattr(self.alg, "set_entropy_coef", None)
            if setter is not None:
                setter(entropy)
            else:
                self.alg.entropy_coef = entropy
            if lead:
                print(f"iteration {iteration}: entropy coefficient {entropy:g} (agent.schedule)")
        if std is not None:
            old = set_action_std(self.alg.actor, std)
            if lead:
                print(f"iteration {iteration}: action std set to {std:g} (agent.schedule; was "
                      f"{min(old):.3f}-{max(old):.3f})")

    def save(self, path: str, infos: dict | None = None) -> None:
        infos = dict(infos or {})
        env = getattr(self.env, "env", None)
        if env is not None and hasattr(env, "state_dict"):
            infos["env_state"] = env.state_dict()
        infos["train_time"] = self.train_time + [self._segment()]
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = infos
        with atomic_path(path) as tmp:
            torch.save(saved, tmp)
        self.logger.save_model(path, self.current_learning_iteration)

    def load_checkpoint(self, path: Path, actor_only: bool = False) -> int:
        """Load weights, optimiser and env state; returns the next iteration to run.
        ``actor_only`` (playing, exporting): the actor and the env state alone, so that a
        checkpoint plays on after the critic's inputs changed."""
        load_cfg = {"actor": True, "iteration": True} if actor_only else None
        try:
            infos = self.load(str(path), load_cfg=load_cfg, map_location=str(self.device))
        except Exception as exc:  # a truncated or foreign file, or another observation layout / network
            hint = ""
            if "size mismatch" in str(exc):
                hint = ("\n  its networks do not fit this config: the observations or the layers changed since"
                        " it was trained; start a new run, or resume it with the code it was trained with")
            raise ConfigError(f"cannot load checkpoint {path}: {exc}{hint}") from None
        env = getattr(self.env, "env", None)
        if infos and "env_state" in infos and env is not None and hasattr(env, "load_state_dict"):
            env.load_state_dict(infos["env_state"])
        self.train_time = list((infos or {}).get("train_time", []))
        self.current_learning_iteration += 1
        self._first_iteration = self.current_learning_iteration
        return self.current_learning_iteration

    def _segment(self) -> dict:
        """This process's share of the run: its device, its iterations and their seconds (the
        logger's sum of rollout and update times), so that a run resumed in chunks, on whatever
        cards, says how long it trained where (``training_time``). With WBPOSE_CONCURRENT_RUNS=<n>
        in the environment (n > 1: an A/B's arms sharing one card, as scripts/gpu_chunk.sh runs them)
        the segment adds ``concurrent_runs``: each run then trained at about 1/n of its rate."""
        device = str(self.device)
        name = torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else "cpu"
        segment = {"device": name, "num_envs": int(self.env.num_envs), "from_iteration": self._first_iteration,
                   "to_iteration": int(self.current_learning_iteration),
                   "seconds": round(float(getattr(self.logger, "tot_time", 0.0)), 1)}
        shared = os.environ.get("WBPOSE_CONCURRENT_RUNS", "")
        if shared.isdigit() and int(shared) > 1:
            segment["concurrent_runs"] = int(shared)
        return segment


def training_time(checkpoint: dict) -> dict[str, float]:
    """Seconds of training behind a loaded checkpoint, per device name (its ``train_time``
    record; empty for a checkpoint written without one)."""
    total: dict[str, float] = {}
    for segment in (checkpoint.get("infos") or {}).get("train_time", []):
        total[segment["device"]] = total.get(segment["device"], 0.0) + float(segment["seconds"])
    return total


CHECKPOINT_KEYS = ("actor_state_dict", "iter", "infos")
"""What every checkpoint a Runner wrote holds; resuming also needs the critic and the optimiser."""
RESUME_KEYS = ("critic_state_dict", "optimizer_state_dict")


def read_checkpoint(path: Path, resume: bool = False) -> dict:
    """A checkpoint's contents, loaded on the CPU, so that a file the runner could not load (a
    truncated copy, an exported policy, another program's file) is refused before an env is
    built for it; ``resume``: with what training goes on from, not the actor alone."""
    import warnings

    try:
        # torch.load of a TorchScript file warns and loads it with torch.jit.load (which warns of
        # its deprecation); it is refused below
        with warnings.catch_warnings(), quiet_torchscript_deprecation():
            warnings.simplefilter("ignore", UserWarning)
            data = torch.load(path, map_location="cpu", weights_only=False)  # as rsl_rl's runner loads it
    except Exception as exc:
        reason = str(exc).strip().split(". ")[0].splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"cannot load checkpoint {path}: not a file torch.save wrote ({reason})") from None
    if not isinstance(data, dict):
        hint = (": an exported TorchScript policy (play.py and deploy.py take it as policy=, train.py as init_policy=)"
                if isinstance(data, torch.jit.ScriptModule) else "")
        raise ConfigError(f"cannot load checkpoint {path}: not a training checkpoint"
                          f"{hint or f' (a {type(data).__name__})'}")
    missing = [k for k in CHECKPOINT_KEYS + (RESUME_KEYS if resume else ()) if k not in data]
    if missing:
        raise ConfigError(f"cannot load checkpoint {path}: not a training checkpoint of this runner "
                          f"(no {', '.join(missing)})")
    return data


def checkpoint_iteration(path: Path) -> int | None:
    """The iteration in a checkpoint's name (model_<it>.pt), None for another name."""
    m = _MODEL_RE.search(Path(path).name)
    return int(m.group(1)) if m else None


def checkpoints(run: Path) -> list[Path]:
    found = [(int(m.group(1)), p) for p in run.glob("model_*.pt") if (m := _MODEL_RE.search(p.name))]
    return [p for _, p in sorted(found)]


def latest_run(log_root: Path, task: str) -> Path | None:
    """The newest run of ``task`` that holds a checkpoint."""
    root = log_root / task
    if not root.is_dir():
        return None
    runs = sorted((p for p in root.iterdir() if p.is_dir() and checkpoints(p)), key=lambda p: p.name)
    return runs[-1] if runs else None


def latest_run_any(log_root: Path) -> tuple[str, Path] | None:
    """(task, run) of the run, over all tasks, whose newest checkpoint is the most recent."""
    best = None
    if log_root.is_dir():
        for task_dir in (p for p in log_root.iterdir() if p.is_dir()):
            run = latest_run(log_root, task_dir.name)
            if run is not None:
                stamp = checkpoints(run)[-1].stat().st_mtime
                if best is None or stamp > best[0]:
                    best = (stamp, task_dir.name, run)
    return None if best is None else (best[1], best[2])


def resolve_checkpoint(checkpoint: str, log_root: Path, task: str) -> tuple[Path, Path]:
    """(run folder, checkpoint file) from ``checkpoint=`` or the latest run of the task."""
    if checkpoint:
        path = Path(checkpoint)
        if path.is_dir():
            found = checkpoints(path)
            if not found:
                raise ConfigError(f"no model_<it>.pt checkpoint in {path}")
            return path, found[-1]
        if not path.is_file():
            raise ConfigError(f"checkpoint not found: {path}")
        return path.parent, path
    run = latest_run(log_root, task)
    if run is None:
        raise ConfigError(f"no checkpoint of task {task!r} under {log_root}; train one first: "
                          f"python train.py task={task}")
    return run, checkpoints(run)[-1]


def action_std(actor) -> list[float] | None:
    """The per-action std of an rsl_rl actor's Gaussian (None for other distributions)."""
    dist = getattr(actor, "distribution", None)
    kind = getattr(dist, "std_type", None)
    if kind == "scalar" and hasattr(dist, "std_param"):
        std = dist.std_param.clamp(*dist.std_range)
    elif kind == "log" and hasattr(dist, "log_std_param"):
        std = dist.log_std_param.clamp(*dist.log_std_range).exp()
    else:
        return None
    return [float(x) for x in std.detach().cpu()]


def _set_action_std(actor, std: list[float]) -> None:
    dist = actor.distribution
    value = torch.tensor(std, dtype=torch.float32)
    with torch.no_grad():
        if dist.std_type == "scalar":
            dist.std_param.copy_(value.to(dist.std_param.device))
        else:
            dist.log_std_param.copy_(value.log().to(dist.log_std_param.device))


def set_action_std(actor, std: float) -> list[float]:
    """Set every action's exploration std of an rsl_rl Gaussian actor (in place, so optimiser
    and CUDA graph keep their tensor); returns the std it had. ValueError for another
    distribution, or a std outside its clamp range."""
    old = action_std(actor)
    if old is None:
        raise ValueError("the actor has no Gaussian std to set")
    low, high = actor.distribution.std_range
    if not low <= std <= high:
        raise ValueError(f"outside the distribution's std range [{low}, {high}]")
    _set_action_std(actor, [float(std)] * len(old))
    return old


def read_init_policy(path: Path, take_std: bool = True) -> tuple[Any, dict]:
    """(TorchScript module, policy.json metadata) of ``init_policy=``, both read and checked as
    files, so that a run refuses a bad one before its env is built. With ``take_std``, the
    metadata's action_std, where it has one, must be one positive number per joint it names."""
    jit = load_torchscript(path, "init_policy")
    meta = load_policy_metadata(path)
    std, joints = meta.get("action_std"), meta.get("joint_names")
    if take_std and std is not None:
        count = len(joints) if isinstance(joints, list) else None
        if (not isinstance(std, list) or count is not None and len(std) != count
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in std)):
            raise ConfigError(f"{path.with_suffix('.json')}: action_std must be "
                              f"{'' if count is None else f'{count} '}positive numbers, got {std}")
    return jit, meta


def check_init_policy_config(path: Path, meta: dict, env_cfg: Any) -> None:
    """ConfigError where ``init_policy=``'s metadata already disagrees with the env's config: the
    joints its actions drive (in order) and the names of its policy observation's terms. Both
    are known from the config alone, so a policy of another task is refused before the env is
    built; the terms' sizes and the network are checked once it is (``init_actor_from_policy``)."""
    from wbpose import robots
    from wbpose.managers.base import resolve_joints

    meta_file = path.with_suffix(".json").name
    robot_joints = list(robots.get(env_cfg.scene.robot).joint_names)
    ours = [robot_joints[i] for name, term in env_cfg.actions.items()
            for i in resolve_joints(robot_joints, list(term.joint_names or ()), f"env.actions.{name}.joint_names")]
    joints = meta.get("joint_names")
    if joints is not None and list(joints) != ours:
        raise ConfigError(f"init_policy={path}: its joints {joints} (from {meta_file}) are not this task's {ours}")
    layout = (meta.get("observation") or {}).get("layout")
    group = env_cfg.observations.get("policy")
    if layout is not None and group is not None:
        theirs_obs = [row.get("name") for row in layout if isinstance(row, dict)]
        ours_obs = [name for name, term in group.terms.items() if term is not None]
        if theirs_obs != ours_obs:
            raise ConfigError(f"init_policy={path}: its observation terms (from {meta_file}) are not this task's:"
                              f" {theirs_obs} here {ours_obs}")


def init_actor_from_policy(runner: Runner, env, path: Path, take_std: bool = True,
                           loaded: tuple[Any, dict] | None = None) -> str:
    """Start the actor (weights and observation normaliser) from an exported TorchScript policy
    (``wbpose.export.export_policy``'s policy.pt, or a shipped one in policies/); the critic and
    the optimiser start fresh. The policy's metadata, where a policy.json lies beside it, must name the env's
    joints in its order; its ``action_std`` (the training's exploration noise, which exports
    record; older ones lack it) becomes the actor's std when ``take_std``, else the std is
    ``agent.actor.init_std``'s. ``loaded``: what ``read_init_policy`` gave for ``path``, read
    before the env was built. Returns where the std came from."""
    jit, meta = read_init_policy(path, take_std) if loaded is None else loaded
    meta_file = path.with_suffix(".json")
    check_init_policy_config(path, meta, env.cfg)  # joints and term names; then the terms' sizes
    ours = list(env.action_manager.joint_names)
    layout = (meta.get("observation") or {}).get("layout")
    if layout is not None:  # the same size is not the same observation
        theirs_obs = [(row.get("name"), list(row.get("slice", []))) for row in layout if isinstance(row, dict)]
        ours_obs = [(row["name"], row["slice"]) for row in env.observation_manager.layout("policy")]
        if theirs_obs != ours_obs:
            raise ConfigError(f"init_policy={path}: its observation layout (from {meta_file.name}) is not this task's:"
                              f"\n  its:  {theirs_obs}\n  here: {ours_obs}")
    actor = runner.alg.actor
    mine = actor.state_dict()
    theirs = {k: v for k, v in jit.state_dict().items() if k.startswith(("obs_normalizer.", "mlp."))}
    wrong = [f"{k} {tuple(v.shape)} (here {tuple(mine[k].shape) if k in mine else 'none'})"
             for k, v in theirs.items() if k not in mine or mine[k].shape != v.shape]
    missing = [k for k in mine if k.startswith(("obs_normalizer.", "mlp.")) and k not in theirs]
    if wrong or missing:
        raise ConfigError(f"init_policy={path}: its network does not fit this task's actor "
                          f"(observations, actions or layers differ): {', '.join(wrong + missing)}")
    actor.load_state_dict({k: v.to(mine[k].device, mine[k].dtype) for k, v in theirs.items()}, strict=False)
    if not take_std:
        return "agent.actor.init_std"
    std = meta.get("action_std")
    if std is None or action_std(actor) is None:
        return f"agent.actor.init_std ({meta_file.name if meta else 'no metadata'} has no action_std)"
    if (not isinstance(std, list) or len(std) != len(ours)
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in std)):
        raise ConfigError(f"{meta_file}: action_std must be {len(ours)} positive numbers, got {std}")
    _set_action_std(actor, std)
    return f"{meta_file.name}'s action_std"


def dump_params(run: Path, env_cfg: Any, agent_cfg: Any) -> None:
    """A run's resolved configs, params/env.yaml and agent.yaml (``config=`` reads them back)."""
    dump_yaml(to_dict(env_cfg), run / "params" / "env.yaml")
    dump_yaml(to_dict(agent_cfg), run / "params" / "agent.yaml")
