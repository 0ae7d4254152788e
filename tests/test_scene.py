"""robots/alma/scene.xml: the robot on a floor for tools outside wbpose, with the physics that
training steps it with."""

import fnmatch
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from wbpose import tasks
from wbpose.robots import get
from wbpose.sim import build_model
from wbpose.sim.model import home_state
from wbpose.sim.simulation import apply_sim_options

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "robots" / "alma" / "scene.xml"
# every mjOption field a scene's physics depends on (wind, magnetic, o_*: zero and unused)
OPTIONS = ("timestep", "gravity", "integrator", "cone", "jacobian", "solver", "iterations", "ls_iterations",
           "tolerance", "ls_tolerance", "impratio", "noslip_iterations", "ccd_iterations", "density",
           "viscosity", "disableflags", "enableflags")
# the geom fields contacts are made of
CONTACT_FIELDS = ("contype", "conaffinity", "condim", "friction", "solref", "solimp", "margin", "gap",
                  "priority")


def _geom(mjm, name, field):
    return getattr(mjm, f"geom_{field}")[mjm.geom(name).id]


@pytest.fixture(scope="module")
def scene():
    return mujoco.MjModel.from_xml_path(str(SCENE))


@pytest.fixture(scope="module")
def training():
    """ALMA as the training simulation compiles it, with the training task's physics settings."""
    robot = get("alma")
    mjm = build_model(robot)
    apply_sim_options(mjm, tasks.get("pose_tracking").env_cfg().sim)
    return robot, mjm


def test_scene_loads_with_a_floor_and_the_robots_18_actuated_joints(scene, training):
    robot, _ = training
    floor = scene.geom("floor")
    assert floor.type == mujoco.mjtGeom.mjGEOM_PLANE and floor.bodyid == 0
    assert scene.nlight >= 1
    assert scene.nu == 18
    assert tuple(scene.joint(int(scene.actuator_trnid[i, 0])).name for i in range(scene.nu)) == robot.joint_names


@pytest.mark.parametrize("field", OPTIONS)
def test_scene_options_are_the_training_simulations(scene, training, field):
    np.testing.assert_array_equal(getattr(scene.opt, field), getattr(training[1].opt, field))


@pytest.mark.parametrize("field", CONTACT_FIELDS)
def test_scene_floor_makes_the_training_grounds_contacts(scene, training, field):
    np.testing.assert_array_equal(_geom(scene, "floor", field), _geom(training[1], "ground", field))


def test_scene_robot_geoms_make_the_training_contacts(scene, training):
    mjm = training[1]
    for name in (*training[0].foot_geoms, *training[0].knee_geoms, *training[0].base_geoms):
        for field in CONTACT_FIELDS:
            np.testing.assert_array_equal(_geom(scene, name, field), _geom(mjm, name, field))


def test_scene_home_keyframe_is_the_training_reset_and_the_robot_stands_on_it(scene, training):
    robot, mjm = training
    key = scene.key("home")
    qpos, _, ctrl = home_state(mjm, robot)
    np.testing.assert_allclose(key.qpos, qpos)
    np.testing.assert_allclose(key.ctrl, robot.default_joint_pos)
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, key.id)
    for _ in range(round(1.0 / scene.opt.timestep)):
        mujoco.mj_step(scene, data)
    assert data.qpos[2] > 0.8 * robot.spawn_height
    # upright: the base's z axis within ~15 degrees of the world's
    up = np.empty(9)
    mujoco.mju_quat2Mat(up, data.qpos[3:7])
    assert up[8] > 0.96


def test_the_package_ships_the_scene():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    rel = SCENE.relative_to(ROOT / "robots").as_posix()
    assert any(fnmatch.fnmatch(rel, pattern) for pattern in data["wbpose.robots"])
