"""locomotion_flat: the locomotion task (env_cfg.py) on a plane: no terrain, reset states
standing at q_def, no terrain curriculum, and Isaac Lab's ANYmal-D flat weights (flat
orientation -5, joint torque -2.5e-5, feet air time 0.5)."""

from __future__ import annotations

import dataclasses

from wbpose.managers import EventTermCfg
from wbpose.tasks.locomotion import mdp
from wbpose.tasks.locomotion.env_cfg import LocomotionEnvCfg


@dataclasses.dataclass
class LocomotionFlatEnvCfg(LocomotionEnvCfg):
    def __post_init__(self):
        # new objects, not edits in place: dataclasses.replace() hands the same ones to the copy
        self.scene = dataclasses.replace(self.scene, terrain=None)
        self.events = {**self.events, "reset_robot": EventTermCfg(mdp.reset_to_default, mode="reset",
                                                                  params={"joint_pos_noise": 0.0})}
        self.curriculum = {k: v for k, v in self.curriculum.items() if k != "terrain_levels"}
        weights = {"flat_orientation": -5.0, "joint_torque": -2.5e-5, "feet_air_time": 0.5}
        self.rewards = {k: dataclasses.replace(v, weight=weights[k]) if k in weights and v is not None else v
                        for k, v in self.rewards.items()}
