"""Shared fixtures: one compiled ALMA model, simulations on Warp's CPU device.

Kernels compile once per distinct model (cached in ~/.cache/warp), so every test uses the
same model; simulations that a test mutates are built per test (cheap once compiled).
"""

import copy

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
