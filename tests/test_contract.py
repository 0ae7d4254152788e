"""policy.json is the whole contract: an integrator who reads only it and the robot's MJCF builds the
simulation training ran and the observation the env computes.

The observation here is written from the contract's words alone (its fields and each layout
row's definition), on C MuJoCo, independently of deploy.py's ObservationBuilder; deploy.py's
builder is then held against it too."""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]

NEW_FIELDS = ("ground", "solver_options", "actuation", "episode_start", "payload", "observation_noise",
              "previous_action", "metrics")


@pytest.fixture(scope="module")
def contract(exported_flat_run):
    _, run_dir = exported_flat_run
    return json.loads((run_dir / "exported" / "policy.json").read_text())


def mjcf_of(meta: dict) -> Path:
    return ROOT / "robots" / meta["robot"] / meta["mjcf"]


# ----------------------------------------------------------------------------- from the words alone
def contract_model(meta: dict) -> mujoco.MjModel:
    """The MJCF plus the contract's ground, stepped with its solver options."""
    spec = mujoco.MjSpec.from_file(str(mjcf_of(meta)))
    g = meta["ground"]
    assert g["type"] == "plane"
    spec.worldbody.add_geom(name=g["geom"], type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1],
                            pos=[0, 0, g["height_m"]], friction=g["friction"], condim=g["condim"],
                            solref=g["solref"], solimp=g["solimp"], margin=g["margin"], gap=g["gap"],
                            priority=g["priority"], contype=g["contype"], conaffinity=g["conaffinity"])
    m = spec.compile()
    o = meta["solver_options"]
    m.opt.timestep = o["timestep"]
    m.opt.iterations, m.opt.ls_iterations = o["iterations"], o["ls_iterations"]
    m.opt.cone = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[o["cone"]]
    m.opt.impratio = o["impratio"]
    return m


def rot(quat) -> np.ndarray:
    r = np.empty(9)
    mujoco.mju_quat2Mat(r, np.asarray(quat, dtype=float))
    return r.reshape(3, 3)


def observation_from_words(meta: dict, m: mujoco.MjModel, d: mujoco.MjData, previous_action: np.ndarray,
                           target_pos: np.ndarray, target_quat: np.ndarray) -> np.ndarray:
    """Each layout row as its definition says (the integrator off: offset_k = 0), clipped, scaled."""
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    r_base = d.xmat[base].reshape(3, 3)  # the base body's frame
    vel = np.empty(6)  # (angular, linear) of the body frame's origin, world frame
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, base, vel, 0)
    ee = m.site(meta["ee_site"]).id
    offsets = np.asarray(meta["keypoints"]["offsets_ee"])
    r_ee, r_target = d.site_xmat[ee].reshape(3, 3), rot(target_quat)
    values = {
        "projected_gravity": r_base.T @ np.array([0.0, 0.0, -1.0]),
        "base_lin_vel": r_base.T @ vel[3:],
        "base_ang_vel": r_base.T @ vel[:3],
        "joint_pos": np.array([d.qpos[m.jnt_qposadr[m.joint(j).id]] for j in meta["joint_names"]])
        - np.asarray(meta["default_joint_pos"]),
        "last_action": previous_action,
        "keypoint_error": np.concatenate([r_base.T @ ((target_pos + r_target @ o) - (d.site_xpos[ee] + r_ee @ o))
                                          for o in offsets]),
    }
    obs = np.zeros(meta["observation"]["dim"])
    for row in meta["observation"]["layout"]:
        value = values[row["name"]]
        if row["clip"] is not None:
            value = np.clip(value, *row["clip"])
        lo, hi = row["slice"]
        obs[lo:hi] = value * row["scale"]
    return obs


# ----------------------------------------------------------------------------- the tests
def test_policy_json_states_every_part_of_the_contract(contract, alma):
    meta = contract
    assert set(NEW_FIELDS) <= set(meta)
    assert meta["ground"]["type"] == "plane" and meta["ground"]["friction"] == pytest.approx([1.0, 0.005, 0.0001])
    assert meta["solver_options"]["cone"] == "pyramidal" and meta["solver_options"]["impratio"] == 100.0
    act = meta["actuation"]
    assert act["pd"] == "mjcf_position_actuators" and act["damping_implicit"] is True
    assert act["kp"] == meta["pd_gains"]["stiffness"] and act["kv"] == meta["pd_gains"]["damping"]
    assert "add no PD of your own" in act["rule"] and "before scaling" in act["rule"]
    start = meta["episode_start"]
    # the evaluation env that exported leaves the training-only arm start out: read from the run's params
    assert [r["term"] for r in start["training"]["reset"]] == ["reset_robot", "arm_start"]
    assert "params/env.yaml" in start["training"]["source"]
    assert start["training"]["target_frame"].startswith("taken at the reset state")
    assert start["deploy"]["settle_s"] == 1.0 and "after settling" in start["deploy"]["target_frame"]
    assert meta["payload"]["body"] == alma.ee_body and meta["payload"]["added_mass_range_kg"] == [0.0, 2.0]
    assert meta["observation_noise"]["deployment"].startswith("none")
    assert meta["observation_noise"]["training_half_width"]["base_lin_vel"] == 0.1
    assert meta["previous_action"]["initial"] == [0.0] * len(meta["joint_names"])
    assert meta["metrics"]["window_steps"] == round(meta["command"]["reward_window_s"] / meta["control_dt"])
    integ = meta["command"]["integrator"]
    assert "per keypoint, not per axis" in integ["norm"] and "t = n * control_dt" in integ["first_step"]
    assert "episode_start" in meta["fall"]["rule"] and meta["fall"]["ground_contact_n"]["base"] == 1.0
    for row in meta["observation"]["layout"]:
        assert row["definition"] and "clip" in row
    lin = next(r for r in meta["observation"]["layout"] if r["name"] == "base_lin_vel")
    assert "origin of body base" in lin["definition"] and "imu_linvel" in lin["definition"]


def test_the_contracts_simulation_is_trainings(contract, pose_env):
    """The MJCF with the contract's ground and options steps as the training model does (both on
    C MuJoCo, from the same state and PD targets), and its actuators are the contract's."""
    meta, env = contract, pose_env
    mine, trained = contract_model(meta), env.sim.mjm
    g, t = mine.geom(meta["ground"]["geom"]), trained.geom("ground")
    for field in ("type", "friction", "condim", "solref", "solimp", "margin", "gap", "priority", "contype",
                  "conaffinity", "pos"):
        np.testing.assert_array_equal(getattr(g, field), getattr(t, field), err_msg=field)
    for field in ("timestep", "integrator", "solver", "cone", "impratio", "iterations", "ls_iterations",
                  "noslip_iterations", "disableflags"):
        assert getattr(mine.opt, field) == getattr(trained.opt, field), field
    acts = [mine.actuator(j).id for j in meta["joint_names"]]
    act = meta["actuation"]
    np.testing.assert_array_equal(mine.actuator_gainprm[acts, 0], act["kp"])
    np.testing.assert_array_equal(-mine.actuator_biasprm[acts, 2], act["kv"])
    np.testing.assert_array_equal(mine.actuator_ctrlrange[acts], act["ctrl_range"])
    np.testing.assert_array_equal(mine.actuator_forcerange[acts], act["force_range"])
    # the same state and targets, one control step on each model
    env.set_training(False)
    for _ in range(10):
        env.step(torch.rand(4, 18) * 0.6 - 0.3)
    datas = [mujoco.MjData(m) for m in (mine, trained)]
    q_def, scale = np.asarray(meta["default_joint_pos"]), np.asarray(meta["action_scale"])
    for d, m in zip(datas, (mine, trained)):
        d.qpos[:] = env.sim.qpos[1].double().numpy()
        d.qvel[:] = env.sim.qvel[1].double().numpy()
        d.ctrl[[m.actuator(j).id for j in meta["joint_names"]]] = q_def + scale * 0.4
        for _ in range(meta["decimation"]):
            mujoco.mj_step(m, d)
    np.testing.assert_allclose(datas[0].qpos, datas[1].qpos, atol=1e-9)
    np.testing.assert_allclose(datas[0].qvel, datas[1].qvel, atol=1e-7)


def test_the_observation_from_the_contracts_words_equals_the_envs(contract, pose_env):
    from wbpose.apps.deploy import ObservationBuilder, Robot

    meta, env = contract, pose_env
    env.set_training(False)
    torch.manual_seed(2)
    for _ in range(15):
        obs, *_ = env.step(torch.rand(4, 18) * 0.6 - 0.3)
    m = contract_model(meta)
    d = mujoco.MjData(m)
    robot = Robot(mjcf_of(meta), meta)
    build = ObservationBuilder(meta)
    cmd = env.command("ee_pose")
    assert cmd.integral_gain == 0.0 and meta["command"]["integrator"]["gain"] == 0.0  # offsets 0
    for w in range(4):
        qpos, qvel = env.sim.qpos[w].double().numpy(), env.sim.qvel[w].double().numpy()
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        action = env.action_manager.action[w].double().numpy()
        words = observation_from_words(meta, m, d, action, cmd.target_pos_w[w].double().numpy(),
                                       cmd.target_quat_w[w].double().numpy())
        np.testing.assert_allclose(words, obs["policy"][w].double().numpy(), atol=1e-5)
        robot.data.qpos[:], robot.data.qvel[:] = qpos, qvel
        mujoco.mj_forward(robot.model, robot.data)
        sensors = build(robot, action, cmd.target_keypoints_w[w].double().numpy())
        np.testing.assert_allclose(sensors, words, atol=1e-5)


def test_the_first_observation_of_an_episode_has_the_previous_action_of_the_contract(contract, pose_env):
    meta, env = contract, pose_env
    env.set_training(False)
    obs, _ = env.reset()
    row = next(r for r in meta["observation"]["layout"] if r["name"] == "last_action")
    lo, hi = row["slice"]
    np.testing.assert_array_equal(obs["policy"][:, lo:hi].numpy(),
                                  np.tile(meta["previous_action"]["initial"], (env.num_envs, 1)))


def test_a_policy_json_without_the_new_fields_still_deploys_on_the_same_ground(contract):
    """A policy.json from before these fields: deploy.py reads it with the defaults, which are the
    ground and options a new export states."""
    from wbpose.apps.deploy import Robot, check_contract

    shipped = json.loads((ROOT / "policies" / "pose_tracking_alma.json").read_text())
    shipped = {k: v for k, v in shipped.items() if k not in NEW_FIELDS}
    check_contract(shipped, ROOT / "policies" / "pose_tracking_alma.pt")
    old, new = (Robot(mjcf_of(contract), meta).model for meta in (shipped, contract))
    for field in ("friction", "condim", "solref", "solimp", "margin", "gap", "priority", "contype", "conaffinity",
                  "pos"):
        np.testing.assert_array_equal(getattr(old.geom("ground"), field), getattr(new.geom("ground"), field))
    for field in ("cone", "impratio", "iterations", "ls_iterations"):
        assert getattr(old.opt, field) == getattr(new.opt, field)


def test_bad_new_fields_are_named(contract, tmp_path):
    from wbpose.apps.deploy import Robot, check_contract
    from wbpose.errors import ConfigError

    with pytest.raises(ConfigError, match="ground"):
        Robot(mjcf_of(contract), {**contract, "ground": {"friction": "grippy"}})
    with pytest.raises(ConfigError, match="solver_options"):
        Robot(mjcf_of(contract), {**contract, "solver_options": {"cone": "round"}})
    with pytest.raises(ConfigError, match="action_clip"):
        check_contract({**contract, "actuation": {"action_clip": [[-1.0], [1.0]]}}, tmp_path / "p.pt")
    layout = [dict(row) for row in contract["observation"]["layout"]]
    layout[0]["clip"] = [1.0]
    with pytest.raises(ConfigError, match="clip must be null"):
        check_contract({**contract, "observation": {**contract["observation"], "layout": layout}}, tmp_path / "p.pt")
