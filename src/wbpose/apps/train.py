"""Training: ``python train.py task=<name> [key=value ...]``.

    task=pose_tracking  num_envs=4096  max_iterations=1500  seed=42  device=cuda
    resume=true         continue the latest run of the task (or checkpoint=<file|run>)
    log_root=logs/rsl_rl   config=<params/env.yaml|agent.yaml|params dir>
    env.<path>=value    agent.<path>=value   (e.g. agent.algorithm.learning_rate=3e-4)

Runs go to <log_root>/<task>/<timestamp>/; a resumed run continues in its own folder at the
iteration after its last checkpoint, with the curriculum state it had.
"""

from __future__ import annotations

import datetime
from pathlib import Path

from wbpose.apps.common import build_configs, check_arguments, load_task
from wbpose.cli import CliError, parse_overrides

EXTRA = {"resume": False, "checkpoint": "", "log_root": "logs/rsl_rl", "run_name": ""}


def main(argv: list[str]) -> int:
    overrides = parse_overrides(argv)
    check_arguments(overrides, EXTRA)
    task = load_task(overrides.get("task"))
    env_cfg, agent_cfg, args = build_configs(task, overrides, EXTRA)
    log_root = Path(args["log_root"])

    resume_from = None
    if args["resume"] or args["checkpoint"]:
        from wbpose.rl import resolve_checkpoint

        run_dir, resume_from = resolve_checkpoint(args["checkpoint"], log_root, task.name)
    else:
        stamp = datetime.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
        run_dir = log_root / task.name / (stamp + (f"_{args['run_name']}" if args["run_name"] else ""))

    import torch

    from wbpose.envs import ManagerBasedRLEnv
    from wbpose.envs.rsl_rl import RslRlVecEnv
    from wbpose.rl import Runner, dump_params

    torch.manual_seed(agent_cfg.seed)
    env = ManagerBasedRLEnv(env_cfg)
    env.set_training(True)
    vec = RslRlVecEnv(env)
    run_dir.mkdir(parents=True, exist_ok=True)
    dump_params(run_dir, env_cfg, agent_cfg)
    runner = Runner(vec, agent_cfg.to_rsl_rl(), log_dir=str(run_dir), device=str(env.device))
    if resume_from is not None:
        start = runner.load_checkpoint(resume_from)
        print(f"resuming {run_dir} from {resume_from.name} at iteration {start}")
    iterations = int(agent_cfg.max_iterations)
    if iterations < 1:
        raise CliError("max_iterations must be >= 1")
    runner.learn(iterations, init_at_random_ep_len=agent_cfg.init_at_random_ep_len and resume_from is None)
    print(f"run folder: {run_dir}")
    return 0
