"""Headless rollouts of a trained policy, with the task's metrics: ``python play.py [key=value]``.

    (no arguments)        the policy shipped in policies/, else the latest local run
    task=pose_tracking    checkpoint=<model_N.pt | run folder>   log_root=logs/rsl_rl
    policy=<policy.pt>    an exported TorchScript policy (its policy.json beside it)
    num_envs=16 episodes=1 device=cpu   report=<file.json> (default: inside the run)
    max_steps=0           stop after that many control steps even if episodes remain (0: no limit)
    terrain=stairs_up level=9   evaluate on one terrain type (and one difficulty level; default:
                          worlds spread over all levels); figures are also reported per type
    export=true           write <run>/exported/policy.pt, policy.onnx and policy.json
    video=true            render world 0 to <run>/play.gif (video_file=<.gif|.mp4>, video_steps=300), through
                          MuJoCo's offscreen renderer (EGL or OSMesa)
    plot=true             histograms of both errors to <run>/play_errors.png (needs matplotlib)
    viewer=true           MuJoCo's viewer on world 0, the EE target (green) and the EE (red) drawn as
                          frames, at the robot's pace (needs a display)
    progress_s=15         a progress line every so many seconds of a long rollout (0: none)
    suite=transitions     the transition benchmark (suite_moves=12 episodes per move), below
    env.<path>=value      overrides of the run's env config
    print_config=true     print the env config as played (no curriculum, no training-only events)
                          and the agent config, as one YAML document with env: and agent:
                          sections, and exit, building and writing nothing
    verbose=true          Warp's banner and kernel-module loads too (off by default)

For the pose task every completed command contributes its position error |dp| and orientation error (angle of
q_meas * conj(q_cmd)), averaged over the reward window and at its end; the table shows mean,
median and 90th percentile next to the paper's figures. The task's events stay on (EE payload,
EE impulses, base pushes); observation noise is off. An exported policy whose policy.json has a
command integrator (``command.integrator``, mdp/commands.py) plays with it, as deploy.py runs it,
unless the command line sets ``env.commands.<name>.params.integral_*``; likewise with the contact
options it was trained with (``contact_options``), unless the command line sets ``env.sim.cone``
or ``env.sim.impratio``. A world that falls (a failure term, not a time-out) counts in the
failures; the command it fell in has no errors, unless it ended in the same step. The report's
``per_failure`` says, for each fall, the command it fell in, how long into it, the term that
ended the episode ("unstable": none, the simulation diverged), and that command's target (the
``target_heading_*`` below).
Each command also records the share of its control steps in which an arm link touched the trunk,
a leg or another arm link (``arm_body_contact_share``; the report's ``arm_body_contact`` sums it up).

``suite=transitions`` is the transition benchmark: the arm jams on the body when it moves between
distant targets, and random targets rarely ask for that. One world per episode of two fixed
targets, from a standing reset: the first in a move's start region, the second in its end region
(low front to high rear, across the body, left to right, high to ground level and back:
``wbpose.targets.TRANSITIONS``), ``suite_moves`` episodes per move, drawn as training draws them
with a fixed seed. Flat ground (``terrain=flat level=0`` where the task's terrain has it), one
episode per world. ``per_move`` gives each move's second targets: errors, share over 5 and 20 cm,
falls, the share over 20 cm or fallen, and arm-body contact; ``all`` over every move.
deploy.py runs the same suite on C MuJoCo.

``per_command`` and ``per_failure`` give each command's ``place`` in its episode too (1 for the
first, which starts from the reset's pose; numbered again from 1 after a fall or a time-out), and
``per_place`` sums the errors up by that place. ``per_command``'s ``target_heading_m`` is each
target's position where the sampler drew it: in the heading frame of the base at the episode's
start (x forward, z up, m), and ``target_heading_quat`` its orientation there (w, x, y, z), so
that errors can be sorted by where the targets were and the commands run again
(scripts/analysis/errors_by_target.py, scripts/analysis/rerun_from_reset.py).

Another task's command term gives its own figures (``evaluation()``, the locomotion task's
velocity errors, e.g.); a command without one gets the figures of any task: episodes, how they
ended, their lengths and returns (``wbpose.apps.evaluation.EpisodeEvaluation``).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

from wbpose.apps.common import build_configs, check_arguments, config_yaml, for_evaluation, load_task, make_env
from wbpose.apps.common import tasks_help as help_appendix  # noqa: F401  (--help lists the tasks)
from wbpose.cli import parse_overrides
from wbpose.config import COUNT, NON_NEGATIVE, Bound
from wbpose.errors import ConfigError, closest
from wbpose.export import check_policy_path, load_policy_metadata, load_torchscript
from wbpose.io import check_output_dir, check_output_path
from wbpose.utils.stats import format_tail, percentiles, tail_shares, write_report

def _shipped_dir() -> Path | None:
    import importlib.util

    spec = importlib.util.find_spec("wbpose.policies")
    return Path(list(spec.submodule_search_locations)[0]) if spec and spec.submodule_search_locations else None


SHIPPED = _shipped_dir()
DEFAULT_TASK = "pose_tracking"
EXTRA = {"checkpoint": "", "policy": "", "log_root": "logs/rsl_rl", "episodes": 1, "export": False,
         "report": "", "max_steps": 0, "terrain": "", "level": -1, "video": False, "video_file": "",
         "video_steps": 300, "plot": False, "plot_file": "",
         "print_config": False, "verbose": False, "suite": "", "suite_moves": 12, "viewer": False,
         "progress_s": 15.0}
# max_steps 0: until every world has played its episodes; level -1: the worlds spread over all levels
BOUNDS = {"episodes": COUNT, "max_steps": NON_NEGATIVE, "level": Bound(low=0, allow=(-1,)), "video_steps": COUNT,
          "suite_moves": COUNT, "progress_s": NON_NEGATIVE}
SUITE_SEED = 0
"""The transition suite's draw: deploy.py's default seed, so that both run targets of one draw."""
PLAY_NUM_ENVS = 16
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg")
# playing the shipped policy with no arguments: a few hundred commands on flat ground
SHIPPED_EVAL = {"task": "pose_tracking_flat", "num_envs": 64, "episodes": 2}
# the paper's simulation figures, flat ground, added mass in [0, 2] kg, 10 000 commands (means)
PAPER_FLAT_MEAN = {"position_error_window_cm": 0.83, "orientation_error_window_deg": 3.45}


def shipped_policy() -> Path | None:
    """The first policy in policies/ (or in $WBPOSE_POLICIES, a folder that replaces it)."""
    folder = Path(os.environ["WBPOSE_POLICIES"]) if os.environ.get("WBPOSE_POLICIES") else SHIPPED
    found = sorted(folder.glob("*.pt")) if folder is not None and folder.is_dir() else []
    return found[0] if found else None




class PoseEvaluation:
    """The pose-tracking figures of an evaluation rollout (``wbpose.apps.evaluation.term_rollout``'s
    protocol): each completed command's errors, where its target was, its terrain, its place in the
    episode and the share of its steps with an arm link on the body; each fall with its cause.
    With ``max_commands`` a world is done once it completed that many commands of its episode."""

    READS = ("command_index", "episode_commands", "just_completed", "last", "targets_in_start_heading",
             "time_in_command")
    """What it reads of the command term: the pose task's command has them, another task's need not."""

    @classmethod
    def fits(cls, cmd) -> bool:
        return cmd is not None and all(hasattr(cmd, name) for name in cls.READS)

    def __init__(self, env, max_commands: int = 0):
        import torch

        self.env, self.cmd, self.max_commands = env, env.command_manager.primary, max_commands
        self.records = {k: [] for k in ("pos_window", "rot_window", "pos_final", "rot_final")}
        self.terrain_of_world = [env.terrain_col_types[int(t)] for t in env.terrain_types.tolist()]
        self.terrain_records: list[str] = []
        # which command each record is: (world, its index in the world's stream of targets), so that
        # two policies' reports pair command by command (python -m wbpose.tools.compare)
        self.ids: dict[str, list[int]] = {"world": [], "command": [], "place": []}
        self.targets: list[list[float]] = []
        self.target_quats: list[list[float]] = []
        # each fall: the world, the command it fell in (numbered as above) and its place in the episode,
        # how long into that command, the failure term(s) that ended it, its terrain, and that command's
        # target as per_command gives it
        self.falls: dict[str, list] = {"world": [], "command": [], "place": [], "time_in_command_s": [],
                                       "cause": [], "terrain": [], "target_heading_m": [],
                                       "target_heading_quat": [], "arm_body_contact_share": []}
        # control steps of each world's current command, and those of them with an arm link on the body
        self.command_steps = torch.zeros(env.num_envs, device=env.device)
        self.touching_steps = torch.zeros(env.num_envs, device=env.device)
        self.contact: list[float] = []
        env.sim.arm_body_contact()  # the mujoco backend records it from the next step on

    def before_step(self) -> None:
        # read before the step: a reset within it zeroes both; a command's place in its episode
        # is one more than the commands the episode had completed before it
        cmd = self.cmd
        self.time_in_command = cmd.time_in_command.clone()
        self.place = cmd.episode_commands.long() + 1
        # each target where the sampler drew it: in the heading frame of the base at its episode's
        # start (a completion resamples it and a reset moves that frame within the step)
        self.target_h, self.target_quat_h = cmd.targets_in_start_heading()

    def step(self, extras: dict, active):
        import torch

        env, cmd, falls, place = self.env, self.cmd, self.falls, self.place
        done_cmd = cmd.just_completed & active
        self.command_steps += 1.0
        self.touching_steps += env.sim.arm_body_contact()
        touching_share = self.touching_steps / self.command_steps
        self.contact += touching_share[done_cmd].tolist()
        for key in self.records:
            self.records[key] += cmd.last[key][done_cmd].tolist()
        worlds = done_cmd.nonzero().flatten()
        self.terrain_records += [self.terrain_of_world[i] for i in worlds.tolist()]
        self.ids["world"] += worlds.tolist()
        self.ids["command"] += (cmd.command_index[worlds] - 1).tolist()  # a completion has resampled
        self.ids["place"] += place[worlds].tolist()
        self.targets += self.target_h[worlds].tolist()
        self.target_quats += self.target_quat_h[worlds].tolist()
        fell = (extras["terminated"] & active).nonzero().flatten()
        if len(fell):
            terms = env.termination_manager
            falls["world"] += fell.tolist()
            falls["command"] += (cmd.command_index[fell] - 1).tolist()  # the reset drew the next one
            falls["place"] += place[fell].tolist()
            falls["time_in_command_s"] += (self.time_in_command[fell] + env.step_dt).tolist()
            # the terms that ended each episode (the manager's last_cause, set by the step's reset)
            falls["cause"] += terms.failure_causes(fell)
            falls["terrain"] += [self.terrain_of_world[i] for i in fell.tolist()]
            falls["target_heading_m"] += self.target_h[fell].tolist()
            falls["target_heading_quat"] += self.target_quat_h[fell].tolist()
            falls["arm_body_contact_share"] += touching_share[fell].tolist()
        new_command = cmd.just_completed | extras["terminated"] | extras["time_outs"]
        self.command_steps.masked_fill_(new_command, 0.0)
        self.touching_steps.masked_fill_(new_command, 0.0)
        # the world has played what it was to play
        return done_cmd & (place >= self.max_commands) if self.max_commands else None

    def progress(self) -> str:
        return f"{len(self.records['pos_window'])} commands, {len(self.falls['world'])} falls"

    def summary(self) -> dict[str, Any]:
        records, ids, contact = self.records, self.ids, self.contact
        deg = 180.0 / math.pi

        def grouped(keys: list) -> dict[str, dict]:
            """The window errors summed up per value of ``keys`` (one per completed command)."""
            out = {}
            for key in sorted(set(keys)):
                sel = [i for i, k in enumerate(keys) if k == key]
                out[str(key)] = {
                    "commands": len(sel),
                    "position_error_window_cm": percentiles([100.0 * records["pos_window"][i] for i in sel]),
                    "orientation_error_window_deg": percentiles([deg * records["rot_window"][i] for i in sel]),
                }
            return out

        pos_window_cm = [100.0 * x for x in records["pos_window"]]
        return {
            "per_terrain": grouped(self.terrain_records),
            # by place in the episode: the first command starts from the reset's q_def, the later ones
            # from wherever the last target left the arm, and the two track differently
            "per_place": grouped(ids["place"]),
            "commands": len(records["pos_window"]),
            "failures": len(self.falls["world"]),
            "position_error_window_cm": percentiles(pos_window_cm),
            "orientation_error_window_deg": percentiles([deg * x for x in records["rot_window"]]),
            "position_error_final_cm": percentiles([100.0 * x for x in records["pos_final"]]),
            "orientation_error_final_deg": percentiles([deg * x for x in records["rot_final"]]),
            "position_tail": tail_shares(pos_window_cm),
            # the share of control steps in which an arm link touches the trunk, a leg or the arm
            "arm_body_contact": {"mean_share": float(sum(contact) / len(contact)) if contact else math.nan,
                                 "commands_touching": int(sum(c > 0.0 for c in contact))},
            "paper_flat_mean": PAPER_FLAT_MEAN,
            "per_command": {"pos_window_cm": pos_window_cm,
                            "rot_window_deg": [deg * x for x in records["rot_window"]],
                            "arm_body_contact_share": contact,
                            "terrain": self.terrain_records, **ids, "target_heading_m": self.targets,
                            "target_heading_quat": self.target_quats},
            "per_failure": self.falls,
        }

    def format(self, result: dict[str, Any]) -> str:
        return format_report(result)


def rollout(env, act, episodes: int, max_steps: int = 0, recorder=None, video_steps: int = 0,
            max_commands: int = 0, viewer=None, progress_s: float = 0.0) -> dict[str, Any]:
    """Run until every world finished ``episodes`` episodes (with ``max_commands``: or completed
    that many commands of its episode); the pose-tracking figures (``PoseEvaluation``).
    ``recorder``, ``viewer`` and ``progress_s``: ``wbpose.apps.evaluation.RolloutAids``."""
    from wbpose.apps.evaluation import term_rollout

    return term_rollout(env, act, PoseEvaluation(env, max_commands), episodes, max_steps, recorder, video_steps,
                        viewer=viewer, progress_s=progress_s)


def format_report(result: dict[str, Any]) -> str:
    causes = Counter(result.get("per_failure", {}).get("cause", []))
    by_cause = f" ({', '.join(f'{name} {n}' for name, n in sorted(causes.items()))})" if causes else ""
    lines = [f"commands {result['commands']}   episodes {result['episodes']}   failures {result['failures']}{by_cause}",
             f"{'metric':<30}{'mean':>9}{'median':>9}{'p90':>9}{'paper mean':>12}"]
    for key in ("position_error_window_cm", "orientation_error_window_deg", "position_error_final_cm",
                "orientation_error_final_deg"):
        s = result[key]
        ref = f"{PAPER_FLAT_MEAN[key]:.2f}" if key in PAPER_FLAT_MEAN else ""
        lines.append(f"{key:<30}{s['mean']:>9.2f}{s['median']:>9.2f}{s['p90']:>9.2f}{ref:>12}")
    if "position_tail" in result:
        lines.append(f"window position error {format_tail(result['position_tail'])} of the commands")
    if "arm_body_contact" in result:
        c = result["arm_body_contact"]
        lines.append(f"an arm link on the body in {c['commands_touching']} commands, {100 * c['mean_share']:.1f} % "
                     f"of their steps")
    groups = [("per terrain (window means)", "", result.get("per_terrain", {})),
              ("per place in episode", "command ", result.get("per_place", {}))]
    for title, label, table in groups:
        if len(table) > 1:
            lines.append(f"{title:<30}{'commands':>9}{'pos cm':>9}{'rot deg':>9}")
            for name, r in table.items():
                lines.append(f"{label + name:<30}{r['commands']:>9}{r['position_error_window_cm']['mean']:>9.2f}"
                             f"{r['orientation_error_window_deg']['mean']:>9.2f}")
    return "\n".join(lines)


def evaluation_conditions(env, env_cfg) -> dict:
    """What else makes two evaluations comparable (``wbpose.tools.compare`` checks it): the ground
    the worlds stand on (a run's ``params/`` may hold another scene than the task's), the physics
    backend and the payload range of any term randomising a mass."""
    out = {"ground": "plane" if env.terrain is None else "terrain", "backend": env_cfg.sim.backend}
    masses = {name: [float(x) for x in term.params["mass_range"]]
              for name, term in env_cfg.events.items() if "mass_range" in (term.params or {})}
    if masses:
        out["mass_range"] = masses
    return out


def check_inputs(jit, env, policy_file: str, task_name: str) -> None:
    """ConfigError unless the policy takes the task's policy observation (a policy of another
    task, e.g.): one call on the first world's observation, before the rollout."""
    import torch

    obs = env.get_observations()["policy"][:1]
    dim = obs.shape[-1]
    try:
        with torch.inference_mode():
            jit(obs)
    except RuntimeError as exc:
        meta = load_policy_metadata(Path(policy_file))
        wants = f" ({meta['observation']['dim']} inputs, task {meta.get('task')!r})" if "observation" in meta else ""
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"policy={policy_file}{wants} does not take task {task_name!r}'s observation of {dim} values: "
                          f"{first}") from None


def check_ground(types: list[str], rows: int, terrain: str, level: int) -> None:
    """ConfigError unless ``terrain`` (empty: any) is one of the column ``types`` and ``level``
    (-1: all) one of the ``rows``."""
    if terrain and terrain not in types:
        raise ConfigError(f"terrain {terrain!r} is not in this task's terrain (available: {', '.join(sorted(set(types)))})")
    if level >= rows:
        raise ConfigError(f"level {level} is out of range: the terrain has levels 0..{rows - 1}")


def ground_of(env_cfg) -> tuple[list[str], int]:
    """The column types and the row count the env will build (a plane: one flat cell), from its
    config alone: what ``place_for_evaluation`` accepts, known before the terrain is made."""
    from wbpose.managers.base import refusal_text
    from wbpose.terrains import column_types

    t = env_cfg.scene.terrain
    if t is None:
        return ["flat"], 1
    try:
        return column_types(t.proportions, t.num_cols), t.num_rows
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"env.scene.terrain.proportions: {refusal_text(exc)}") from None


def place_for_evaluation(env, terrain: str, level: int) -> None:
    """Put every world on the requested terrain type and level (or spread over all levels)."""
    import torch

    rows = env.terrain_origins.shape[0]
    types = env.terrain_col_types
    check_ground(types, rows, terrain, level)
    if terrain:
        cols_t = torch.tensor([i for i, t in enumerate(types) if t == terrain], device=env.device)
        env.terrain_types.copy_(cols_t[torch.arange(env.num_envs, device=env.device) % len(cols_t)])
    idx = torch.arange(env.num_envs, device=env.device)
    env.terrain_levels.copy_(torch.full_like(idx, level) if level >= 0 else (idx // max(len(set(types)), 1)) % rows)
    all_worlds = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    env._reset(all_worlds, episode_ended=False)
    env.command_manager.resample(all_worlds)


def task_of_run(checkpoint: Path) -> str | None:
    """The registered task a checkpoint was trained on: its run lives in <log_root>/<task>/<run>/."""
    from wbpose import tasks

    run = checkpoint if checkpoint.is_dir() else checkpoint.parent
    return run.parent.name if run.parent.name in tasks.names() else None


def resolve_source(overrides: dict) -> tuple[str, str, Path | None, Path | None, bool]:
    """(task, policy file, run folder, checkpoint, shipped) of what to play: policy=,
    checkpoint=, the shipped policy (evaluated on flat ground), or the latest local run; the
    file is read and checked (a ConfigError for one that cannot be played)."""
    policy_file = overrides.get("policy") or ""
    checkpoint = overrides.get("checkpoint") or ""
    if policy_file and checkpoint:
        raise ConfigError("policy= and checkpoint= both name what to play: pass one")
    task_name = overrides.get("task")
    log_root = Path(str(overrides.get("log_root") or EXTRA["log_root"]))

    if task_name is not None:
        load_task(task_name)  # an unknown task= is named before anything is looked up for it
    run_dir = ckpt = None
    policy_meta: dict = {}
    shipped = not policy_file and not checkpoint and task_name is None and shipped_policy() is not None
    if shipped:
        policy_file = str(shipped_policy())
        task_name = SHIPPED_EVAL["task"]
    if policy_file:
        path = check_policy_path(str(policy_file), "policy")
        policy_meta = load_policy_metadata(path)
        # read now, before the task's modules (warp) are imported and its env is built (minutes on
        # a cold cache of reset states): a file that cannot be played is refused in seconds
        load_torchscript(path, "policy")
        if not policy_meta:  # nothing says what the policy was trained on: say what it is played as
            print(f"note: {path.with_suffix('.json').name} is not beside {path}: the policy is played on the defaults "
                  f"of task {task_name or DEFAULT_TASK!r} (no integrator, no contact options of its training)"
                  + ("" if task_name else "; task= names another"))
        task_name = task_name or policy_meta.get("task", DEFAULT_TASK)
    else:
        from wbpose.rl import latest_run, latest_run_any, read_checkpoint, resolve_checkpoint

        if checkpoint:  # the file first, read as the policy above; then the task of its run
            run_dir, ckpt = resolve_checkpoint(str(checkpoint), log_root, str(task_name or DEFAULT_TASK))
            read_checkpoint(ckpt)
            task_name = task_name or task_of_run(Path(str(checkpoint))) or DEFAULT_TASK
        else:
            if task_name is None:
                newest = latest_run_any(log_root)  # no arguments: the latest local run of any task
                task_name = newest[0] if newest else DEFAULT_TASK
            if latest_run(log_root, str(task_name)) is None:
                where = ("policies/ is empty and there is" if shipped_policy() is None else
                         f"policies/ holds only the shipped policy (policy={shipped_policy()}), and there is")
                raise ConfigError(f"no trained policy of {task_name!r}: {where} no run of it under {log_root}; train "
                                  f"one first (python train.py task={task_name}; a quick CPU check: python train.py "
                                  f"task=pose_tracking_flat device=cpu num_envs=16 max_iterations=2)")
            run_dir, ckpt = resolve_checkpoint("", log_root, str(task_name))
            read_checkpoint(ckpt)
    return str(task_name), str(policy_file), run_dir, ckpt, shipped


def integrator_overrides(task, meta: dict, overrides: dict) -> dict:
    """An exported policy's command integrator (policy.json ``command.integrator``) as env
    overrides of the task's commands that have one (``INTEGRATOR_PARAMS``), unless the command
    line sets any of them."""
    integ = (meta.get("command") or {}).get("integrator") or {}
    out: dict = {}
    for name, term in task.env_cfg().commands.items():
        params = getattr(term.func, "INTEGRATOR_PARAMS", None)
        prefix = f"env.commands.{name}.params."
        if params is None or any(prefix + param in overrides for param in params.values()):
            continue
        out.update({prefix + param: integ[key] for key, param in params.items() if key in integ})
    return out


def contact_overrides(meta: dict, overrides: dict) -> dict:
    """An exported policy's contact options (policy.json ``contact_options``: the cone and
    impratio it was trained with in place of the MJCF's) as env.sim overrides, unless the command
    line sets either."""
    from wbpose.contacts import OPTIONS  # imports mujoco: not at module level (choose_gl_backend first)

    if any(f"env.sim.{key}" in overrides for key in OPTIONS):
        return {}
    options = meta.get("contact_options") or {}
    return {f"env.sim.{key}": options[key] for key in OPTIONS if key in options}


def integrator_in_use(env) -> dict | None:
    """The primary command's integral term as the report records it (None when off)."""
    cmd = env.command_manager.primary
    return cmd.integrator() if getattr(cmd, "integral_gain", 0.0) else None


def check_suite(overrides: dict) -> int:
    """The worlds a ``suite=`` runs (0: no suite), its arguments checked before anything loads."""
    from wbpose.targets import SUITES, TRANSITIONS

    suite = overrides.get("suite") or ""
    if not suite:
        if "suite_moves" in overrides:
            raise ConfigError("suite_moves= goes with suite=transitions")
        return 0
    if suite not in SUITES:
        raise ConfigError(f"unknown suite {suite!r}{closest(str(suite), SUITES) or '; choose from ' + ', '.join(SUITES)}")
    given = [key for key in ("num_envs", "episodes", "max_steps") if key in overrides]
    if given:
        raise ConfigError(f"suite={suite} plays one episode per world and sets the worlds itself "
                          f"(suite_moves=<episodes per move>); drop {', '.join(given)}")
    return len(TRANSITIONS) * int(overrides.get("suite_moves", EXTRA["suite_moves"]))


def suite_ground(env, terrain: str, level: int) -> tuple[str, int]:
    """The suite's targets are drawn above flat ground: the terrain's flat type at level 0 unless
    the command line names a terrain."""
    if terrain or env.terrain is None or "flat" not in env.terrain_col_types:
        return terrain, level
    return "flat", 0 if level < 0 else level


def set_suite_targets(env, task_name: str, per_move: int) -> list[str]:
    """The transition suite's targets as each world's sequence (world w: the w-th episode of
    ``wbpose.targets.transition_targets``); returns each world's move."""
    import numpy as np
    import torch

    from wbpose.export import policy_metadata
    from wbpose.targets import transition_targets

    cmd = env.command_manager.primary
    if not hasattr(cmd, "set_target_sequence"):
        raise ConfigError(f"task {task_name!r}: its command takes no fixed targets, so it runs no suite")
    # targets lower than the command's min_height above the ground are drawn again, as in training
    base_height = float((env.reset_base_pos_w[:, 2] - env.env_origins[:, 2]).mean())
    targets, labels = transition_targets(policy_metadata(env, task_name, None), per_move, SUITE_SEED, base_height)
    pos = torch.tensor(np.array([t[0] for t in targets]), dtype=torch.float32).view(env.num_envs, 2, 3)
    quat = torch.tensor(np.array([t[1] for t in targets]), dtype=torch.float32).view(env.num_envs, 2, 4)
    cmd.set_target_sequence(pos.to(env.device), quat.to(env.device))
    return labels[1::2]


def suite_figures(result: dict, moves: list[str]) -> dict:
    """per_move (``wbpose.targets.per_move``) of a suite's rollout, its commands labelled by move:
    completed commands with their errors, fallen ones without."""
    from wbpose.targets import START, per_move

    done, fell = result["per_command"], result["per_failure"]
    label = lambda worlds, places: [START if p == 1 else moves[w] for w, p in zip(worlds, places)]  # noqa: E731
    done["label"] = label(done["world"], done["place"])
    fell["label"] = label(fell["world"], fell["place"])
    nan = [math.nan] * len(fell["world"])
    return {"suite": "transitions", "per_move": per_move(
        done["label"] + fell["label"], done["pos_window_cm"] + nan, done["rot_window_deg"] + nan,
        [False] * len(done["world"]) + [True] * len(fell["world"]),
        done["arm_body_contact_share"] + fell["arm_body_contact_share"])}


def main(argv: list[str]) -> int:
    overrides = parse_overrides(argv)
    if overrides.get("video") is True:
        from wbpose.apps.media import choose_gl_backend

        choose_gl_backend()  # before anything imports mujoco
    check_arguments(overrides, EXTRA, BOUNDS)
    if overrides.get("viewer") is True:
        from wbpose.apps.media import check_display

        check_display()
    suite_worlds = check_suite(overrides)
    task_name, policy_file, run_dir, ckpt, shipped = resolve_source(overrides)
    task = load_task(task_name)
    cfg_overrides = {k: v for k, v in overrides.items() if k not in ("policy", "task")}
    # the world count's defaults give way to either of its keys (build_configs refuses both given)
    worlds_given = "num_envs" in cfg_overrides or "env.scene.num_envs" in cfg_overrides
    if shipped:
        if not worlds_given:
            cfg_overrides["num_envs"] = SHIPPED_EVAL["num_envs"]
        cfg_overrides.setdefault("episodes", SHIPPED_EVAL["episodes"])
    if run_dir is not None and (run_dir / "params").is_dir():
        theirs = task_of_run(run_dir)
        if overrides.get("task") and theirs and theirs != task.name and "config" not in overrides:
            raise ConfigError(f"checkpoint={overrides.get('checkpoint') or run_dir} is of a run of task {theirs!r}, which "
                              f"play.py plays with that run's config: leave task={task.name} out (flat ground: "
                              f"terrain=flat level=0)")
        cfg_overrides.setdefault("config", str(run_dir / "params"))  # play what was trained
    if suite_worlds:  # one world per episode of the suite, played once
        cfg_overrides.pop("env.scene.num_envs", None)
        cfg_overrides.update(num_envs=suite_worlds, episodes=1)
    elif "num_envs" not in cfg_overrides and "env.scene.num_envs" not in cfg_overrides:
        cfg_overrides["num_envs"] = PLAY_NUM_ENVS
    if policy_file:
        meta = load_policy_metadata(Path(policy_file))
        cfg_overrides.update(integrator_overrides(task, meta, cfg_overrides) | contact_overrides(meta, cfg_overrides))
    env_cfg, agent_cfg, args = build_configs(task, cfg_overrides, EXTRA, BOUNDS)
    if args["verbose"]:  # Warp's module loads and banner, which wbpose.sim turns off
        from wbpose.sim import warp_logging

        warp_logging(True)
    if args["print_config"]:
        print(config_yaml(for_evaluation(env_cfg), agent_cfg), end="")
        return 0
    if args["export"] and policy_file:
        raise ConfigError("export=true exports a checkpoint=<run folder or model_<N>.pt>; "
                          + ("with neither, play.py plays the shipped policy, exported already" if shipped else
                             "policy= is already an exported policy"))
    source = str(policy_file or ckpt)
    # every place written to, checked now too, the defaults as well as what the command line named
    out_dir = run_dir if run_dir is not None else Path("logs/play")
    if args["report"]:
        report = Path(args["report"])
    elif run_dir is not None:
        report = run_dir / "play_report.json"
    else:
        report = Path("logs/play") / (Path(source).stem + "_report.json")
    video_file = Path(args["video_file"] or out_dir / "play.gif")
    plot_file = Path(args["plot_file"] or out_dir / "play_errors.png")
    check_output_path(report, "report")
    if args["video"] or args["video_file"]:
        check_output_path(video_file, "video_file", (".gif", ".mp4"))
    if args["plot"] or args["plot_file"]:
        check_output_path(plot_file, "plot_file", PLOT_SUFFIXES)
    if args["export"]:
        check_output_dir(run_dir / "exported")
    # the optional packages the outputs need, before the rollout rather than at its end
    if args["video"]:
        from wbpose.apps.media import require_video_writer

        require_video_writer(video_file)
    if args["plot"]:
        from wbpose.extras import require

        require("matplotlib", "plot=true")
    check_ground(*ground_of(env_cfg), args["terrain"], args["level"])
    from wbpose.apps.common import note_cpu_fallback

    note_cpu_fallback(env_cfg)

    env = make_env(for_evaluation(env_cfg))
    labels = None
    if args["suite"]:
        args["terrain"], args["level"] = suite_ground(env, args["terrain"], args["level"])
        labels = set_suite_targets(env, task.name, args["suite_moves"])
    place_for_evaluation(env, args["terrain"], args["level"])
    env.set_training(False)
    if policy_file:
        jit = load_torchscript(policy_file, "policy", map_location=str(env.device))
        check_inputs(jit, env, policy_file, task.name)
        act = lambda obs: jit(obs["policy"])  # noqa: E731
    else:
        from tensordict import TensorDict

        from wbpose.envs.rsl_rl import RslRlVecEnv
        from wbpose.rl import Runner

        vec = RslRlVecEnv(env)
        runner = Runner(vec, agent_cfg.to_rsl_rl(), log_dir=None, device=str(env.device))
        runner.load_checkpoint(ckpt, actor_only=True)  # the critic may have other inputs by now
        policy = runner.get_inference_policy(str(env.device))
        act = lambda obs: policy(TensorDict(dict(obs), batch_size=[env.num_envs]))  # noqa: E731
        if args["export"]:
            from wbpose.export import export_policy, policy_metadata

            written = export_policy(runner, env, run_dir / "exported", policy_metadata(env, task.name, ckpt))
            print("exported: " + ", ".join(str(p) for p in written.values()))

    from wbpose.apps.evaluation import EpisodeEvaluation, evaluation_of, term_rollout

    # a task whose command term brings its own figures (wbpose.apps.evaluation) reports those
    own = None if labels else evaluation_of(env)
    if own is None and not PoseEvaluation.fits(env.command_manager.primary):  # neither: what every task has
        own = EpisodeEvaluation(env)
    if own is not None and args["plot"]:
        raise ConfigError(f"plot=true draws pose-tracking error histograms; task {task.name!r} reports its own figures")
    recorder = None
    if args["video"]:
        from wbpose.apps.media import VideoRecorder

        recorder = VideoRecorder(env, video_file)
    viewer = None
    if args["viewer"]:
        from wbpose.apps.media import Viewer

        viewer = Viewer(env)
    if own is None:
        own = PoseEvaluation(env, max_commands=2 if labels else 0)
    try:
        result = term_rollout(env, act, own, args["episodes"], args["max_steps"], recorder, args["video_steps"],
                              viewer=viewer, progress_s=args["progress_s"])
    finally:
        if viewer is not None:
            viewer.close()
    if labels:
        result.update(suite_figures(result, labels))
    targets_from = (f"suite {args['suite']}, {args['suite_moves']} per move" if labels else
                    "the task's command sampler")
    result = {"task": task.name, "policy": source, "num_envs": env.num_envs, "device": str(env.device),
              "seed": env_cfg.seed, "terrain": args["terrain"] or "all", "level": args["level"],
              **evaluation_conditions(env, env_cfg), "targets_from": targets_from,
              "integrator": integrator_in_use(env), **result}
    print(f"task {task.name}   policy {source}   envs {env.num_envs}   device {env.device}")
    if result["integrator"]:
        i = result["integrator"]
        print(f"command integrator: gain {i['gain']:g}/s from {i['start_s']:g} s into each command, keypoints "
              f"within {100 * i['max_error_m']:g} cm, offsets up to {100 * i['limit_m']:g} cm "
              f"(env.commands.<name>.params.integral_gain=0: the policy alone)")
    print(own.format(result))
    if labels:
        from wbpose.targets import format_per_move  # imports mujoco: not at module level (choose_gl_backend first)

        print(format_per_move(result["per_move"]))
    write_report(report, result)
    print(f"report written to {report}")
    if recorder is not None:
        print(f"video written to {recorder.save()}")
    if args["plot"]:
        from wbpose.apps.media import save_histograms

        png = save_histograms(result, result["per_command"], plot_file)
        print(f"histograms written to {png}")
    return 0


if __name__ == "__main__":  # python -m wbpose.apps.play, as python play.py
    import sys

    from wbpose.cli import run as run_command

    sys.exit(run_command(main))
