"""The robot description every part of wbpose reads: files, joint order, default pose, gains.

A robot lives in ``robots/<name>/`` as an MJCF plus a module that builds one ``RobotCfg``.
The MJCF is the physics; this config is what the rest of the stack needs to know about it
(and what an exported policy's metadata repeats), so the two are checked against each other
when the model is built.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy and mujoco load where they are used: RobotCfg alone imports neither
    import mujoco
    import numpy as np


def dc_motor_limits(joint_vel, saturation, effort, velocity_limit):
    """(low, high) torque bounds of DC motors at speeds ``joint_vel`` (numpy arrays): the
    torque-speed lines ``saturation * (-1 - v / velocity_limit)`` and ``saturation * (1 - v /
    velocity_limit)``, clipped to [-effort, 0] and [0, effort]. The simulation's Warp kernel
    applies the same rule."""
    import numpy as np

    ratio = np.asarray(joint_vel, dtype=float) / velocity_limit
    return np.clip(saturation * (-1.0 - ratio), -effort, 0.0), np.clip(saturation * (1.0 - ratio), 0.0, effort)


@dataclasses.dataclass(frozen=True)
class RobotCfg:
    name: str
    mjcf: Path
    joint_names: tuple[str, ...]
    """Actuated joints in policy order; actuators in the MJCF carry the same names, same order."""
    default_joint_pos: tuple[float, ...]
    """q_def: PD targets and joint angles of the standing pose, in ``joint_names`` order."""
    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    effort_limit: tuple[float, ...]
    velocity_limit: tuple[float, ...]
    base_body: str
    ee_body: str
    ee_site: str
    imu_site: str
    foot_sites: tuple[str, ...]
    foot_geoms: tuple[str, ...]
    knee_geoms: tuple[str, ...]
    base_geoms: tuple[str, ...]
    arm_geoms: tuple[str, ...]
    leg_joint_names: tuple[str, ...]
    arm_joint_names: tuple[str, ...]
    spawn_height: float
    """Base height at which the feet touch flat ground in the default pose."""
    total_mass: float
    """Documented mass (kg) the model is checked against."""
    saturation_effort: tuple[float, ...] = ()
    """DC-motor torque-speed model per joint (Isaac Lab's ``DCMotor``): at joint speed v the
    drive's torque lies within ``[clip(sat * (-1 - v / velocity_limit), -effort_limit, 0),
    clip(sat * (1 - v / velocity_limit), 0, effort_limit)]``, so it cannot drive the joint past
    about ``velocity_limit``; 0 for a joint, or an empty tuple, keeps the plain ``effort_limit``
    clamp of the MJCF's forcerange."""

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for field in ("default_joint_pos", "stiffness", "damping", "effort_limit", "velocity_limit"):
            if len(getattr(self, field)) != n:
                raise ValueError(f"RobotCfg {self.name!r}: {field} has {len(getattr(self, field))} values, "
                                 f"expected one per joint ({n})")
        if self.saturation_effort and len(self.saturation_effort) != n:
            raise ValueError(f"RobotCfg {self.name!r}: saturation_effort has {len(self.saturation_effort)} "
                             f"values, expected none or one per joint ({n})")
        if tuple(self.leg_joint_names) + tuple(self.arm_joint_names) != tuple(self.joint_names):
            raise ValueError(f"RobotCfg {self.name!r}: leg + arm joints must equal joint_names in order")

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def dc_motor_joints(self) -> tuple[int, ...]:
        """Indices (policy order) of the joints under the DC-motor torque-speed model."""
        return tuple(i for i, s in enumerate(self.saturation_effort) if s > 0)

    @property
    def dc_motor_params(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(saturation, effort limit, velocity limit) of the DC-motor joints, in ``dc_motor_joints`` order."""
        return tuple(tuple(getattr(self, f)[i] for i in self.dc_motor_joints)
                     for f in ("saturation_effort", "effort_limit", "velocity_limit"))

    def torque_limits(self, joint_vel):
        """(low, high) torque bounds of the DC-motor joints at speeds ``joint_vel`` (numpy, in
        ``dc_motor_joints`` order): the rule the simulation applies at every substep."""
        import numpy as np

        return dc_motor_limits(joint_vel, *(np.asarray(x, dtype=float) for x in self.dc_motor_params))

    @property
    def default_pose(self) -> dict[str, float]:
        return dict(zip(self.joint_names, self.default_joint_pos))


def arm_and_body_geoms(mjm: mujoco.MjModel, ee_site: int) -> tuple[np.ndarray, np.ndarray]:
    """Two (ngeom,) masks: the arm's geoms (the subtree of the base's child that carries the
    end-effector site) and the rest of the robot's (trunk and legs; the world's geoms, the ground
    among them, are neither). An arm geom touching a body geom or another arm geom is the jam
    the evaluations report."""
    import numpy as np

    arm_root = int(mjm.site_bodyid[ee_site])
    while mjm.body_parentid[mjm.body_parentid[arm_root]] != 0:
        arm_root = int(mjm.body_parentid[arm_root])
    in_arm = np.zeros(mjm.nbody, dtype=bool)
    for b in range(mjm.nbody):  # MuJoCo numbers a body after its parent
        in_arm[b] = b == arm_root or (b > 0 and in_arm[mjm.body_parentid[b]])
    arm = in_arm[mjm.geom_bodyid]
    return arm, (mjm.geom_bodyid > 0) & ~arm
