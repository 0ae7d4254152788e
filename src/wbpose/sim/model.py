"""Building the MuJoCo model: robot MJCF + ground (+ terrain) assembled through ``MjSpec``.

The robot file holds the robot only. Everything the simulation adds around it is added here:
the ground plane (or a terrain, through a callback), and one contact sensor per watched geom
(feet, knees, base) so that per-world contact forces come out of ``sensordata`` with no extra
kernel. Errors name the file and carry MuJoCo's message.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from wbpose.robot import RobotCfg

GROUND_CONTYPE = 1
"""Collision bit of the ground and terrains (the robot's geoms list it in conaffinity)."""

CONTACT_GROUPS = ("feet", "knees", "base")


class ModelError(RuntimeError):
    """A robot file is missing, does not compile, or disagrees with its RobotCfg."""


@dataclasses.dataclass(frozen=True)
class ContactSensorLayout:
    """Where each watched geom's contact sensor sits in ``sensordata``.

    Sensors of one group are contiguous, 4 values each (found, force x, y, z in world).
    """

    start: dict[str, int]
    count: dict[str, int]


def load_spec(path: str | Path) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"robot file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with its parser message
        raise ModelError(f"could not parse robot file {path}: {exc}") from None


def add_ground(spec: mujoco.MjSpec, size: float = 50.0, friction: float = 1.0) -> None:
    """An infinite-looking plane named ``ground`` in the world body."""
    spec.worldbody.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[size, size, 0.1],
        contype=GROUND_CONTYPE,
        conaffinity=0,
        friction=[friction, 0.005, 0.0001],
        rgba=[0.35, 0.4, 0.45, 1.0],
    )


def add_contact_sensors(spec: mujoco.MjSpec, robot: RobotCfg) -> None:
    """One contact sensor per foot, knee and base geom against anything of the world body.

    Terrain geoms belong to the world body, so "world" matches ground and terrain but not the
    robot's own links (an arm touching the trunk is not a base contact).
    """
    for group, geoms in zip(CONTACT_GROUPS, (robot.foot_geoms, robot.knee_geoms, robot.base_geoms)):
        for geom in geoms:
            spec.add_sensor(
                name=f"contact_{group}_{geom}",
                type=mujoco.mjtSensor.mjSENS_CONTACT,
                objtype=mujoco.mjtObj.mjOBJ_GEOM,
                objname=geom,
                reftype=mujoco.mjtObj.mjOBJ_BODY,
                refname="world",
                # data: found (1) + force (2); reduce: net force (3) in the world frame; one slot
                intprm=[1 | 2, 3, 1],
            )


def contact_layout(mjm: mujoco.MjModel, robot: RobotCfg) -> ContactSensorLayout:
    start, count = {}, {}
    for group, geoms in zip(CONTACT_GROUPS, (robot.foot_geoms, robot.knee_geoms, robot.base_geoms)):
        adrs = [int(mjm.sensor_adr[mjm.sensor(f"contact_{group}_{g}").id]) for g in geoms]
        if adrs != list(range(adrs[0], adrs[0] + 4 * len(adrs), 4)):
            raise ModelError(f"contact sensors of group {group!r} are not contiguous in sensordata")
        start[group], count[group] = adrs[0], len(adrs)
    return ContactSensorLayout(start, count)


def build_spec(
    robot: RobotCfg,
    terrain: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjSpec:
    """The robot with a flat ground, or with whatever ``terrain(spec)`` adds to the world body."""
    spec = load_spec(robot.mjcf)
    if terrain is None:
        add_ground(spec)
    else:
        terrain(spec)
    add_contact_sensors(spec, robot)
    return spec


def compile_spec(spec: mujoco.MjSpec, robot: RobotCfg) -> mujoco.MjModel:
    try:
        mjm = spec.compile()
    except Exception as exc:
        raise ModelError(f"could not compile robot file {robot.mjcf}: {exc}") from None
    check_against_config(mjm, robot)
    return mjm


def build_model(robot: RobotCfg, terrain: Callable[[mujoco.MjSpec], None] | None = None) -> mujoco.MjModel:
    return compile_spec(build_spec(robot, terrain), robot)


def check_against_config(mjm: mujoco.MjModel, robot: RobotCfg) -> None:
    """The MJCF and the RobotCfg describe the same robot: order, names, gains, limits."""
    where = f"robot file {robot.mjcf}"
    actuators = tuple(mjm.actuator(i).name for i in range(mjm.nu))
    if actuators != robot.joint_names:
        raise ModelError(f"{where}: actuators {actuators} differ from the config's joint order {robot.joint_names}")
    for i, name in enumerate(robot.joint_names):
        jnt = mjm.actuator_trnid[i, 0]
        if mjm.joint(jnt).name != name:
            raise ModelError(f"{where}: actuator {name} drives joint {mjm.joint(jnt).name}")
    kp = mjm.actuator_gainprm[:, 0]
    kv = -mjm.actuator_biasprm[:, 2]
    effort = mjm.actuator_forcerange[:, 1]
    for label, got, want in (("kp", kp, robot.stiffness), ("kv", kv, robot.damping),
                             ("force limit", effort, robot.effort_limit)):
        bad = np.flatnonzero(~np.isclose(got, want))
        if bad.size:
            i = int(bad[0])
            raise ModelError(f"{where}: {label} of {robot.joint_names[i]} is {got[i]:g} in the MJCF, "
                             f"{want[i]:g} in the config")
    for name in (robot.ee_site, robot.imu_site, *robot.foot_sites):
        if mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, name) < 0:
            raise ModelError(f"{where}: site {name!r} named in the config does not exist")
    for name in (*robot.foot_geoms, *robot.knee_geoms, *robot.base_geoms, *robot.arm_geoms):
        if mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_GEOM, name) < 0:
            raise ModelError(f"{where}: geom {name!r} named in the config does not exist")
    for name in (robot.base_body, robot.ee_body):
        if mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, name) < 0:
            raise ModelError(f"{where}: body {name!r} named in the config does not exist")


def home_state(mjm: mujoco.MjModel, robot: RobotCfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos, qvel, ctrl) of the ``home`` keyframe; standing at q_def when the file has none."""
    key = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        return mjm.key_qpos[key].copy(), mjm.key_qvel[key].copy(), mjm.key_ctrl[key].copy()
    qpos = mjm.qpos0.copy()
    qpos[2] = robot.spawn_height
    qpos[7:7 + robot.num_joints] = robot.default_joint_pos
    return qpos, np.zeros(mjm.nv), np.asarray(robot.default_joint_pos, dtype=float)


def robot_contacts(mjm: mujoco.MjModel, mjd: mujoco.MjData) -> list[tuple[str, str]]:
    """Geom pairs in contact between two robot bodies (ground and terrain left out).

    Runs collision detection on the state in ``mjd`` (C MuJoCo, one world): what the
    collision-free arm workspace sampler and the model tests use.
    """
    mujoco.mj_kinematics(mjm, mjd)
    mujoco.mj_collision(mjm, mjd)
    pairs = []
    for c in mjd.contact[: mjd.ncon]:
        if mjm.geom_bodyid[c.geom1] == 0 or mjm.geom_bodyid[c.geom2] == 0:
            continue
        pairs.append((mjm.geom(c.geom1).name, mjm.geom(c.geom2).name))
    return pairs


def torque_flips(force: np.ndarray, prev: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Which drives chattered in one substep: torque at its limit (to 0.1 %) now and in the
    substep before, with the sign flipped. A saturated PD drive on a joint with too little
    inertia (below kv * timestep / 2) does this every substep and stalls (C MuJoCo, per drive)."""
    at = np.abs(force) > 0.999 * limit
    was = np.abs(prev) > 0.999 * limit
    return at & was & (np.sign(force) != np.sign(prev))
