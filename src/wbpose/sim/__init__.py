"""The MuJoCo-Warp simulation core: model assembly (``model``), N batched worlds (``simulation``)
and their C MuJoCo stepping on the host (``host``, the ``mujoco`` backend)."""

from wbpose.sim.model import ModelError, build_model, build_spec, compile_spec, load_spec, robot_contacts, torque_flips
from wbpose.sim.simulation import (BACKENDS, BROADPHASES, SimCfg, Simulation, init_warp, make_simulation,
                                   resolve_device, warp_logging, worlds_with)

__all__ = [
    "BACKENDS", "BROADPHASES", "ModelError", "SimCfg", "Simulation", "build_model", "build_spec", "compile_spec",
    "init_warp", "load_spec", "make_simulation", "resolve_device", "robot_contacts", "torque_flips", "warp_logging",
    "worlds_with",
]
