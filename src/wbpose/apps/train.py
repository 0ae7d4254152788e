"""Training: ``python train.py task=<name> [key=value ...]``.

    task=pose_tracking  num_envs=4096  max_iterations=12600  seed=42  device=cuda
                        (max_iterations: the run's total; a resumed run trains until it, so that
                        the same command, resumed chunk after chunk, ends where one long run would)
    resume=true         continue the latest run of the task (or checkpoint=<file|run>) with the
                        config it recorded (params/env.yaml, agent.yaml) and the overrides given
                        now, each resumption appended to params/resumes.yaml
                        (run_config=false: the task's current defaults instead of the record;
                        other_task=true: a checkpoint of another task, its weights under this one)
    log_root=logs/rsl_rl   config=<params/env.yaml|agent.yaml|params dir>
    init_policy=<policy.pt> a new run whose actor starts from an exported TorchScript policy
                        (e.g. policies/pose_tracking_alma.pt): weights, observation normaliser
                        and, where its policy.json has one, action_std (agent.actor.init_std=
                        overrides it); critic and optimiser fresh
    critic_warmup=50    with init_policy: the first N iterations train the critic alone
                        (with resume= or checkpoint=: none unless given; the critic then learns
                        at agent.algorithm.learning_rate, e.g. after a reward change)
    action_std=0.1      set the actor's exploration std (every action) after resume= or
                        init_policy= load it: fine-tuning at less noise (appended to params/action_std.yaml)
                        (agent.actor.min_std=0.05 keeps the learned std from falling below 0.05)
    env.<path>=value    agent.<path>=value   (e.g. agent.algorithm.learning_rate=3e-4)
    print_config=true   print the resolved configs (one YAML document, env: and agent: sections,
                        as params/env.yaml and agent.yaml record them; config= reads it back)
                        and exit, building and writing nothing
    verbose=true        Warp's banner and kernel-module loads too (off by default)
    agent.logger=wandb  the training curves on Weights & Biases too (agent.wandb_project=wbpose;
                        needs the wandb package: pip install -e '.[wandb]'), the run named as its folder

Runs go to <log_root>/<task>/<timestamp>/ (with run_name=<name>: <timestamp>_<name>); a resumed run
continues in its own folder at the iteration after its last checkpoint, with the curriculum state it
had. A run records its resolved configs (params/env.yaml, agent.yaml) and the code it ran: the git
commit, status and diff of wbpose's checkout (git/wbpose.yaml and git/wbpose.diff; each resumption
adds git/wbpose_<iteration>.*), or, installed outside a git checkout, that there is none.

Several GPUs of one host (rsl_rl's multi-GPU PPO over NCCL), one process per GPU:
    torchrun --nproc_per_node=N train.py task=pose_tracking distributed=true
Each process owns cuda:LOCAL_RANK and its own worlds, seeds with seed + RANK, and only rank 0
logs, saves checkpoints and writes params/.
"""

from __future__ import annotations

import contextlib
import datetime
from pathlib import Path

from wbpose.apps.common import build_configs, check_arguments, config_yaml, load_task, make_env, note_cpu_fallback
from wbpose.apps.common import tasks_help as help_appendix  # noqa: F401  (--help lists the tasks)
from wbpose.cli import parse_overrides
from wbpose.config import NON_NEGATIVE, POSITIVE, check_value
from wbpose.errors import ConfigError

RUN_KEYS = ("resume", "checkpoint", "log_root", "run_config", "other_task")
"""Keys that say which run to continue and how, not how to train it: left out of its records."""

EXTRA = {"resume": False, "checkpoint": "", "log_root": "logs/rsl_rl", "run_name": "", "distributed": False,
         "init_policy": "", "critic_warmup": 50, "action_std": 0.0, "run_config": True, "other_task": False,
         "print_config": False, "verbose": False}
BOUNDS = {"critic_warmup": NON_NEGATIVE, "action_std": POSITIVE}  # action_std's default 0.0: not given


def distributed_settings(distributed: bool, environ: dict, device: str, seed: int) -> dict:
    """rank, local_rank, world_size, device and seed of this process (validated).

    torchrun sets WORLD_SIZE, RANK and LOCAL_RANK; rsl_rl's runner reads them too, and requires
    the device to be cuda:LOCAL_RANK.
    """
    world = int(environ.get("WORLD_SIZE", "1"))
    if not distributed:
        if world > 1:
            raise ConfigError(f"started with WORLD_SIZE={world} (torchrun?) but distributed=false: pass distributed=true")
        return {"rank": 0, "local_rank": 0, "world_size": 1, "device": device, "seed": seed}
    if "LOCAL_RANK" not in environ or "RANK" not in environ:
        raise ConfigError("distributed=true needs torchrun's WORLD_SIZE, RANK and LOCAL_RANK: "
                          "torchrun --nproc_per_node=<gpus> train.py task=... distributed=true")
    rank, local = int(environ["RANK"]), int(environ["LOCAL_RANK"])
    if device and not device.startswith("cuda"):
        raise ConfigError(f"distributed=true runs one process per GPU (NCCL); device={device!r} is not a GPU")
    if device not in ("", "cuda", f"cuda:{local}"):
        raise ConfigError(f"distributed=true puts rank {rank} on cuda:{local}; drop device= or pass device=cuda")
    return {"rank": rank, "local_rank": local, "world_size": world, "device": f"cuda:{local}", "seed": seed + rank}


@contextlib.contextmanager
def stop_on_signals(vec):
    """SIGINT (Ctrl-C) and SIGTERM (what `timeout` sends; INT is ignored by default in background
    jobs of a script) end training at the vec env's next step, as a KeyboardInterrupt; a second
    signal raises at once. The caller's handlers are put back at the end (main called from Python).
    """
    import signal

    def _stop(signum, frame):
        if vec.stop_signal is not None:
            raise KeyboardInterrupt
        vec.stop_signal = signum

    handlers = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in handlers.items():
            if handler is not None:  # None: installed outside Python, cannot be put back from it
                signal.signal(sig, handler)


def _warm_critic(runner, updates: int, class_name: str, critic_lr: float | None = None) -> None:
    """The critic alone trains for ``updates`` iterations (at ``critic_lr``, default the current
    rate), then the actor's schedule restarts from the floor (SyncFreePPO.freeze_actor; 0: the
    restart alone). An algorithm without freeze_actor takes only 0, which changes nothing."""
    freeze = getattr(runner.alg, "freeze_actor", None)
    if freeze is None:
        if updates:
            raise ConfigError(f"critic_warmup needs agent.algorithm.class_name=wbpose.ppo:SyncFreePPO "
                              f"(this run: {class_name}); or pass critic_warmup=0")
        return
    try:
        freeze(updates, critic_lr=critic_lr)
    except ValueError as exc:
        raise ConfigError(f"critic_warmup={updates}: {exc}") from None


def _recorded_task(params: Path) -> str | None:
    """The experiment (task) name a run's params/agent.yaml records, None without one."""
    from wbpose.io import load_yaml

    agent = params / "agent.yaml"
    data = load_yaml(agent) if agent.is_file() else None
    return data.get("experiment_name") if isinstance(data, dict) else None


def _with_run_config(overrides: dict, task, run_dir: Path, given: dict) -> dict:
    """The overrides of a resumption: the run's recorded configs first (as ``config=``), then
    what this command line gives. A run of another task is refused unless ``other_task=true``,
    which, like ``run_config=false``, takes this task's current defaults instead."""
    params = run_dir / "params"
    theirs, ours = _recorded_task(params), task.agent_cfg().experiment_name
    if theirs is not None and theirs != ours:
        if not given["other_task"]:
            raise ConfigError(f"{run_dir} is a run of {theirs!r} (its params/agent.yaml), not of {ours!r}: pass "
                              f"task={theirs}, or other_task=true to train its weights under {ours!r}")
        return overrides
    if not given["run_config"] or "config" in overrides or not (params / "env.yaml").is_file():
        return overrides
    return {"config": str(params), **overrides}


def _records(path: Path) -> list:
    """The earlier records of a run's params/<history>.yaml (none when it has no file yet); a
    file that is not a YAML list is refused, not replaced: it holds the run's history."""
    if not path.is_file():
        return []
    from wbpose.io import load_yaml

    try:
        records = load_yaml(path)
    except ConfigError as exc:  # malformed YAML
        raise ConfigError(f"{exc}; fix or move it") from None
    if not isinstance(records, list):
        raise ConfigError(f"{path} should hold a list of records, found {type(records).__name__}; fix or move it")
    return records


def main(argv: list[str]) -> int:
    overrides = parse_overrides(argv)
    command = dict(overrides)  # as given, for the run's records
    check_arguments(overrides, EXTRA, BOUNDS)
    task = load_task(overrides.get("task"))
    given = {k: check_value(k, overrides[k], EXTRA[k]) if k in overrides else v for k, v in EXTRA.items()}
    run_name = str(given["run_name"])
    if run_name and (Path(run_name).name != run_name or run_name in (".", "..")):
        raise ConfigError(f"run_name={run_name!r}: a folder name, without path separators or '..'")
    if given["init_policy"] and (given["resume"] or given["checkpoint"]):
        raise ConfigError("init_policy= starts a new run; it does not go with resume= or checkpoint=")
    resumed = None  # (run folder, checkpoint) of a resumed run, resolved before the configs
    if given["resume"] or given["checkpoint"]:
        from wbpose.rl import resolve_checkpoint

        resumed = resolve_checkpoint(str(given["checkpoint"]), Path(given["log_root"]), task.name)
        overrides = _with_run_config(overrides, task, resumed[0], given)
    env_cfg, agent_cfg, args = build_configs(task, overrides, EXTRA, BOUNDS)
    if args["verbose"]:  # Warp's module loads and banner, which wbpose.sim turns off
        from wbpose.sim import warp_logging

        warp_logging(True)
    runner_cfg = agent_cfg.to_rsl_rl()  # checks the algorithm and the networks before the env is built
    if args["print_config"]:  # before the distributed settings, which only a launched process has
        print(config_yaml(env_cfg, agent_cfg), end="")
        return 0
    import os

    agent_cfg.require_logger()  # agent.logger=wandb without the wandb package: refused before the build
    if run_name:
        runner_cfg["run_name"] = run_name  # rsl_rl prints it with every iteration's log
    dist = distributed_settings(args["distributed"], dict(os.environ), env_cfg.device, agent_cfg.seed)
    env_cfg.device, env_cfg.seed, agent_cfg.seed = dist["device"], dist["seed"], dist["seed"]
    note_cpu_fallback(env_cfg)
    lead = dist["rank"] == 0
    log_root = Path(args["log_root"])

    resuming = bool(args["resume"] or args["checkpoint"])
    if "critic_warmup" in overrides and not (args["init_policy"] or resuming):
        raise ConfigError("critic_warmup= goes with init_policy= or resume= (a new run's critic learns along with its actor)")
    if args["init_policy"] and not Path(args["init_policy"]).is_file():
        raise ConfigError(f"init_policy not found: {args['init_policy']}")
    if "action_std" in overrides and "agent.actor.init_std" in overrides:
        raise ConfigError("action_std= and agent.actor.init_std= both set the std: pass one")
    resume_from = None
    if resumed is not None:
        from wbpose.rl import checkpoint_iteration

        run_dir, resume_from = resumed

        done = checkpoint_iteration(resume_from)
        if done is not None and done + 1 >= int(agent_cfg.max_iterations):
            raise ConfigError(f"{resume_from} is iteration {done} of max_iterations={agent_cfg.max_iterations}: the run "
                              f"is complete; pass a larger max_iterations to train on")
    else:
        stamp = datetime.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
        run_dir = log_root / task.name / (stamp + (f"_{args['run_name']}" if args["run_name"] else ""))
    std_records = _records(run_dir / "params" / "action_std.yaml") if "action_std" in overrides else []
    warm_resumed = resuming and "critic_warmup" in overrides  # a reward changed mid-run
    own_critic_lr = agent_cfg.algorithm.critic_learning_rate  # the critic's rate throughout, warm-up too
    critic_lr = float(own_critic_lr or agent_cfg.algorithm.learning_rate)  # the warm-up's rate after a resume
    warm_records = _records(run_dir / "params" / "warmup.yaml") if warm_resumed else []
    resume_records = _records(run_dir / "params" / "resumes.yaml") if resume_from is not None else []
    # what the run reads and where it writes, checked before the env is built (minutes on a cold
    # cache): a garbage file or an unwritable folder is refused now, not after the build
    from wbpose.io import check_output_dir

    if not resuming:
        check_output_dir(log_root, "log_root")
    check_output_dir(run_dir)
    init_loaded = None
    if resume_from is not None:
        from wbpose.rl import read_checkpoint

        read_checkpoint(resume_from, resume=True)
    if args["init_policy"]:
        from wbpose.rl import check_init_policy_config, read_init_policy

        init_loaded = read_init_policy(Path(args["init_policy"]), take_std="agent.actor.init_std" not in overrides)
        check_init_policy_config(Path(args["init_policy"]), init_loaded[1], env_cfg)

    import torch

    from wbpose.envs.rsl_rl import RslRlVecEnv
    from wbpose.rl import Runner, dump_params

    from wbpose.startup import StartupClock

    clock = StartupClock()  # the line at the first iteration's end says where the wait went
    torch.manual_seed(agent_cfg.seed)
    env = make_env(env_cfg)
    env.set_training(True)
    vec = RslRlVecEnv(env)
    clock.mark("env build")
    runner = Runner(vec, runner_cfg, log_dir=str(run_dir), device=str(env.device), schedule=agent_cfg.schedule)
    runner.startup = clock
    if resume_from is not None:
        start = runner.load_checkpoint(resume_from)
        if lead:
            print(f"resuming {run_dir} from {resume_from.name} at iteration {start}")
        if warm_resumed and args["critic_warmup"] > 0:
            _warm_critic(runner, args["critic_warmup"], agent_cfg.algorithm.class_name,
                         None if own_critic_lr else critic_lr)
            if lead:
                print(f"the critic alone trains for the first {args['critic_warmup']} iterations, at learning rate "
                      f"{critic_lr:g}")
    if args["init_policy"]:
        from wbpose.rl import init_actor_from_policy

        std_from = init_actor_from_policy(runner, env, Path(args["init_policy"]),
                                          take_std="agent.actor.init_std" not in overrides, loaded=init_loaded)
        warmup = args["critic_warmup"]
        _warm_critic(runner, warmup, agent_cfg.algorithm.class_name)
        if lead:
            print(f"actor from {args['init_policy']} (action std from {std_from}); the critic alone trains for "
                  f"the first {warmup} iterations")
    if "action_std" in overrides:
        from wbpose.rl import set_action_std

        try:
            old = set_action_std(runner.alg.actor, args["action_std"])
        except ValueError as exc:
            raise ConfigError(f"action_std={args['action_std']}: {exc}") from None
        if lead:
            print(f"action std set to {args['action_std']} (was {', '.join(f'{x:.3f}' for x in old)})")
    if lead:  # only rank 0 writes to the run folder; after the load, so a refused one changes nothing
        run_dir.mkdir(parents=True, exist_ok=True)
        import yaml

        from wbpose.io import atomic_write_text, dump_code_state, remove_stale_temporaries

        for stale in [p for sub in ("", "params", "git") for p in remove_stale_temporaries(run_dir / sub)]:
            print(f"removed {stale}, left by a write that was interrupted")
        if resume_from is None or not (run_dir / "params" / "env.yaml").is_file():
            dump_params(run_dir, env_cfg, agent_cfg)
        else:  # the run's own record stays as it was written; each resumption is appended
            atomic_write_text(run_dir / "params" / "resumes.yaml", yaml.safe_dump(resume_records + [
                {"from_iteration": runner.current_learning_iteration, "checkpoint": resume_from.name,
                 "overrides": {k: v for k, v in command.items() if k not in RUN_KEYS},
                 "run_config": bool(args["run_config"]) and not args["other_task"]}], sort_keys=False))
        # the code that trains: git/wbpose.yaml and .diff for the run, git/wbpose_<iteration>.* for
        # each resumption (the checkout may have changed in between)
        dump_code_state(run_dir / "git", "wbpose" if resume_from is None else
                        f"wbpose_{runner.current_learning_iteration}")

        if args["init_policy"]:
            atomic_write_text(run_dir / "params" / "init.yaml", yaml.safe_dump(
                {"init_policy": str(Path(args["init_policy"]).resolve()), "critic_warmup": args["critic_warmup"],
                 "action_std_from": std_from}, sort_keys=False))
        if warm_resumed:  # each warm-up of a resumed run, appended
            atomic_write_text(run_dir / "params" / "warmup.yaml", yaml.safe_dump(warm_records + [
                {"critic_warmup": args["critic_warmup"], "from_iteration": runner.current_learning_iteration,
                 "critic_lr": critic_lr}], sort_keys=False))
        if "action_std" in overrides:  # each set std, appended (agent.yaml has only the init_std)
            atomic_write_text(run_dir / "params" / "action_std.yaml", yaml.safe_dump(std_records + [
                {"action_std": args["action_std"], "from_iteration": runner.current_learning_iteration,
                 "was": old}], sort_keys=False))
    iterations = int(agent_cfg.max_iterations) - runner.current_learning_iteration  # the run's total
    clock.mark("runner")
    with stop_on_signals(vec):
        try:
            # a resumed run too (as Isaac Lab's and legged_gym's train scripts do): its worlds all start
            # an episode at once, and without random lengths they would keep their commands in step
            # for the whole chunk, every batch of one phase of the 4 s command
            runner.learn(iterations, init_at_random_ep_len=agent_cfg.init_at_random_ep_len)
        except KeyboardInterrupt:  # Ctrl-C, SIGINT or SIGTERM: keep what was learned since the last save
            if not getattr(runner, "updates_done", 0):  # no iteration ran: a save would label old weights anew
                if lead:
                    print("interrupted before the first iteration ended: nothing new to save")
                return 130
            if lead:
                last = run_dir / f"model_{runner.current_learning_iteration}.pt"
                runner.save(str(last))
                print(f"interrupted: saved {last}")
            return 130
    if lead:
        print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":  # python -m wbpose.apps.train, as python train.py
    import sys

    from wbpose.cli import run as run_command

    sys.exit(run_command(main))
