"""Shared fixtures: one compiled ALMA model, simulations on Warp's CPU device.

Kernels compile once per distinct model (cached in ~/.cache/warp), so every test uses the
same model; simulations that a test mutates are built per test (cheap once compiled).
"""

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wbpose.robots import get
from wbpose.sim import SimCfg, Simulation, build_model


@pytest.fixture(scope="session")
def alma():
    return get("alma")


@pytest.fixture(scope="session")
def alma_model(alma):
    return build_model(alma)


@pytest.fixture
def make_sim(alma, alma_model):
    """Factory: a fresh Simulation of ALMA on flat ground, on the CPU."""

    def make(num_worlds=4, **kw):
        return Simulation(copy.copy(alma_model), alma, SimCfg(num_worlds=num_worlds, device="cpu", **kw))

    return make


@pytest.fixture(scope="module")
def pose_env():
    """A 4-world pose_tracking env on the CPU, shared by a test module."""
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs = 4
    cfg.device = "cpu"
    cfg.sim.max_speed, cfg.sim.max_base_speed = 500.0, 15.0  # not the defaults: a test sees them arrive
    return ManagerBasedRLEnv(cfg)


ROOT = Path(__file__).resolve().parents[1]

# what each script of the repo runs: ``python <script> args`` is ``sys.exit(run(main))`` of these
MAINS = {"train.py": "wbpose.apps.train", "play.py": "wbpose.apps.play", "deploy.py": "wbpose.apps.deploy",
         "wbpose.tools.ship": "wbpose.tools.ship", "wbpose.tools.logs": "wbpose.tools.logs",
         "wbpose.tools.compare": "wbpose.tools.compare",
         "wbpose.tools.curve": "wbpose.tools.curve", "wbpose.tools.workspace": "wbpose.tools.workspace",
         "wbpose.terrains": "wbpose.terrains.__main__",
         "wbpose.bench": "wbpose.bench.__main__",
         "wbpose.tasks.locomotion.collect_states": "wbpose.tasks.locomotion.collect_states"}


def run_script(script, *args, cwd, env=None, check=True):
    """``python <script> args`` (``script="-m"``: ``python -m args[0] args[1:]``), as a CompletedProcess.

    The scripts of ``MAINS`` run in this interpreter, in ``cwd`` with ``env`` as os.environ and
    stdout / stderr captured: torch, warp and the compiled kernels stay loaded, so a short play
    takes about a second instead of 15-20 s. cwd, os.environ and torch's thread count are put
    back afterwards; an exception other than ConfigError fails the test with its traceback. What
    needs a process of its own (signals, what a script imports, the interpreter's exit) uses
    subprocess. ``WBPOSE_TEST_SUBPROCESS=1`` runs every script in a new interpreter instead.
    ``check``: assert exit status 0."""
    import importlib
    import io
    import os
    from contextlib import redirect_stderr, redirect_stdout

    argv = [str(a) for a in args]
    name, argv = (argv[0], argv[1:]) if script == "-m" else (script, argv)
    if name not in MAINS or os.environ.get("WBPOSE_TEST_SUBPROCESS"):
        head = ["-m", name] if script == "-m" else [str(ROOT / script)]
        out = subprocess.run([sys.executable, *head, *argv], cwd=cwd, capture_output=True, text=True, timeout=600,
                             env=env)
    else:
        import torch

        from wbpose.cli import run

        main = importlib.import_module(MAINS[name]).main
        saved_cwd, saved_env, threads = os.getcwd(), dict(os.environ), torch.get_num_threads()
        stdout, stderr = io.StringIO(), io.StringIO()
        try:
            os.chdir(cwd)
            if env is not None:
                os.environ.clear()
                os.environ.update(env)
            with redirect_stdout(stdout), redirect_stderr(stderr):
                try:
                    rc = run(main, argv)
                except SystemExit as exc:  # a main that exits instead of returning its status
                    rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        finally:
            os.chdir(saved_cwd)
            os.environ.clear()
            os.environ.update(saved_env)
            torch.set_num_threads(threads)
        out = subprocess.CompletedProcess([name, *argv], rc, stdout.getvalue(), stderr.getvalue())
    if check:
        assert out.returncode == 0, (out.stdout[-3000:], out.stderr[-3000:])
    return out


@pytest.fixture(scope="session")
def flat_run(tmp_path_factory):
    """A two-iteration pose_tracking_flat run of train.py (8 worlds, CPU): (work folder, run folder).
    Shared by the end-to-end and deploy tests; tests may add checkpoints or re-export it."""
    work = tmp_path_factory.mktemp("flat_run")
    run_script("train.py", "task=pose_tracking_flat", "num_envs=8", "max_iterations=2", "device=cpu", "log_root=logs",
            cwd=work)
    runs = list((work / "logs" / "pose_tracking_flat").iterdir())
    assert len(runs) == 1
    return work, runs[0]


@pytest.fixture(scope="session")
def exported_flat_run(flat_run):
    """flat_run with its export (play.py export=true) under <run>/exported."""
    work, run_dir = flat_run
    if not (run_dir / "exported" / "policy.pt").is_file():
        run_script("play.py", f"checkpoint={run_dir}", "num_envs=2", "max_steps=5", "export=true", "device=cpu", cwd=work)
    return work, run_dir


def nearest_row_gap(rows: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
    """For each row, the largest elementwise difference to the closest row of ``table``: 0 for a
    whole copy of one of its rows. Elementwise, not torch.cdist, whose matrix-product form is off
    by ~1e-3 in float32 (and depends on the sizes)."""
    return (rows[:, None] - table[None].to(rows)).abs().amax(dim=2).min(dim=1).values


def arm_start_env(device: str, graph: bool, n: int = 32):
    """pose_tracking_flat with every training reset starting the arm from the workspace set and
    half-second episodes (time-outs reset every world at steps 25, 50, ...)."""
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs = n
    cfg.device = device
    cfg.sim.graph_env_step = graph
    cfg.episode_length_s = 0.5
    cfg.events["arm_start"].params["probability"] = 1.0
    env = ManagerBasedRLEnv(cfg)
    env.set_training(False)
    return env


def check_arm_starts_follow_set_training(env) -> None:
    """Resets before set_training(True) start the arm at q_def, those after from stored
    configurations (whole rows of the term's set), whether the step is eager or replayed."""
    names = env.robot.joint_names
    arm = [names.index(j) for j in env.robot.arm_joint_names]
    q_def = torch.tensor(env.robot.default_joint_pos, device=env.device)[arm]
    stored = env.event_manager.terms["arm_start"].instance.arm_q
    zero = torch.zeros(env.num_envs, env.action_manager.num_actions, device=env.device)
    for _ in range(30):  # the time-outs at step 25 reset every world, not yet training
        env.step(zero)
    torch.testing.assert_close(env.reset_joint_pos[:, arm], q_def.expand(env.num_envs, -1))
    env.set_training(True)
    for _ in range(25):  # the time-outs at step 50, training
        _, rew, _, _ = env.step(zero)
        assert torch.isfinite(rew).all()
    start = env.reset_joint_pos[:, arm]
    assert (nearest_row_gap(start, stored) < 1e-5).all()  # whole stored rows
    assert ((start - q_def).abs().amax(dim=1) > 1e-3).all()
    assert int(env.unstable_count) == 0


class Built(Exception):
    """What the ``cli`` fixture raises where a command would build its env."""


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """``cli(module, *args)``: the command's main in this process, in an empty folder, as the
    command line runs it; building an env raises ``Built`` (the checks are all passed by then)."""
    import importlib

    import wbpose.apps.play
    import wbpose.apps.train
    from wbpose.cli import run

    def no_env(cfg):
        raise Built

    monkeypatch.setattr(wbpose.apps.train, "make_env", no_env)
    monkeypatch.setattr(wbpose.apps.play, "make_env", no_env)
    monkeypatch.chdir(tmp_path)

    def call(module, *args):
        rc = run(importlib.import_module(module).main, [str(a) for a in args])
        out = capsys.readouterr()
        return rc, out.err
    return call


# What builds a simulation (mujoco_warp kernels on the CPU: minutes from a cold kernel cache) or
# trains; a test that needs one of these, directly or through another fixture, is ``slow``, and
# ``pytest -m "not slow"`` is the quick check that leaves them out.
SLOW_FIXTURES = frozenset({"alma_model", "make_sim", "pose_env", "rough_env", "flat_run", "exported_flat_run",
                           "loco_env"})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SLOW_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
