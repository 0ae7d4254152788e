"""Shared fixtures: one compiled ALMA model, simulations on Warp's CPU device.

Kernels compile once per distinct model (cached in ~/.cache/warp), so every test uses the
same model; simulations that a test mutates are built per test (cheap once compiled).
"""

import copy
import subprocess
import sys
from pathlib import Path

import pytest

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
    return ManagerBasedRLEnv(cfg)


ROOT = Path(__file__).resolve().parents[1]


def run_script(script, *args, cwd):
    """A script of the repo (or ``-m <module>``) in a new interpreter; asserts it succeeded."""
    head = ["-m"] if script == "-m" else [str(ROOT / script)]
    out = subprocess.run([sys.executable, *head, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                         timeout=600)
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
