"""The MuJoCo-Warp simulation core: model assembly (``model``) and N batched worlds (``simulation``)."""

from wbpose.sim.model import ModelError, build_model, build_spec, compile_spec, load_spec, robot_contacts, torque_flips
from wbpose.sim.simulation import SimCfg, Simulation, make_simulation, resolve_device, worlds_with

__all__ = [
    "ModelError", "SimCfg", "Simulation", "build_model", "build_spec", "compile_spec", "load_spec",
    "make_simulation", "resolve_device", "robot_contacts", "torque_flips", "worlds_with",
]
