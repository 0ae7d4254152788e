"""The ALMA model: what compiles, its joint order, mass, collisions, and that it stands."""

import mujoco
import numpy as np
import pytest
import torch

from wbpose.robots import available, get
from wbpose.sim import ModelError, build_model, robot_contacts, torque_flips

ORDER = ("LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE", "LH_HAA", "LH_HFE", "LH_KFE",
         "RH_HAA", "RH_HFE", "RH_KFE", "SH_ROT", "SH_FLE", "EL_FLE", "FA_ROT", "WRIST_1", "WRIST_2")


def test_alma_is_a_shipped_robot_and_unknown_names_get_a_suggestion():
    assert "alma" in available()
    with pytest.raises(KeyError, match="Did you mean 'alma'"):
        get("almaa")


def test_model_compiles_with_18_actuators_in_policy_order(alma_model, alma):
    assert alma_model.nu == 18
    assert tuple(alma_model.actuator(i).name for i in range(alma_model.nu)) == ORDER
    assert alma.joint_names == ORDER
    # each actuator drives the joint of the same name, and qpos holds them in the same order
    for i, name in enumerate(ORDER):
        jnt = alma_model.joint(name)
        assert alma_model.actuator_trnid[i, 0] == jnt.id
        assert alma_model.jnt_qposadr[jnt.id] == 7 + i
    assert alma_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_total_mass_within_5_percent_of_documented(alma_model, alma):
    mass = alma_model.body_subtreemass[alma_model.body(alma.base_body).id]
    assert abs(mass - 60.7) / 60.7 < 0.05
    arm = alma_model.body_subtreemass[alma_model.body("dynaarm_SHOULDER").id]
    assert abs(arm - 9.2) / 9.2 < 0.05


def test_home_keyframe_is_q_def_with_targets_q_def(alma_model, alma):
    key = alma_model.key("home")
    np.testing.assert_allclose(key.qpos[7:], alma.default_joint_pos)
    np.testing.assert_allclose(key.ctrl, alma.default_joint_pos)


def test_joint_limits_from_the_facts(alma_model):
    rng = {n: tuple(alma_model.joint(n).range) for n in ORDER}
    assert rng["LF_HAA"] == pytest.approx((-0.785, 0.611))
    assert rng["RF_HAA"] == pytest.approx((-0.611, 0.785))
    assert rng["EL_FLE"] == pytest.approx((0.0, 3.09))
    assert rng["SH_FLE"] == pytest.approx((-1.72, 1.72))
    assert all(alma_model.jnt_limited[alma_model.joint(n).id] for n in ORDER)


def test_default_pose_is_free_of_self_collision(alma_model):
    d = mujoco.MjData(alma_model)
    mujoco.mj_resetDataKeyframe(alma_model, d, alma_model.key("home").id)
    assert robot_contacts(alma_model, d) == []


def test_arm_folded_into_the_trunk_reports_the_contact(alma_model, alma):
    d = mujoco.MjData(alma_model)
    mujoco.mj_resetDataKeyframe(alma_model, d, alma_model.key("home").id)
    # turned backwards, upper arm level, forearm hanging down through the trunk
    d.qpos[7 + 12:7 + 18] = [np.pi, 1.72, 1.4, 0.0, 0.0, 0.0]
    pairs = robot_contacts(alma_model, d)
    assert any(set(p) & set(alma.arm_geoms) and set(p) & set(alma.base_geoms) for p in pairs)


def test_legs_do_not_collide_with_each_other_or_the_trunk(alma_model, alma):
    legs = [alma_model.geom(g).id for g in (*alma.foot_geoms, *alma.knee_geoms)]
    base = alma_model.geom(alma.base_geoms[0]).id
    for a in legs:
        for b in [*legs, base]:
            ct = alma_model.geom_contype
            ca = alma_model.geom_conaffinity
            assert not (ct[a] & ca[b] or ct[b] & ca[a]), (alma_model.geom(a).name, alma_model.geom(b).name)


def test_feet_shanks_knees_base_and_arm_collide_with_the_ground(alma_model, alma):
    ground = alma_model.geom("ground").id
    ct, ca = alma_model.geom_contype, alma_model.geom_conaffinity
    for g in (*alma.foot_geoms, *alma.knee_geoms, *alma.base_geoms, *alma.arm_geoms, "LF_shank"):
        gid = alma_model.geom(g).id
        assert ct[gid] & ca[ground] or ct[ground] & ca[gid], g


def test_sites_for_ee_imu_and_feet_exist(alma_model, alma):
    for s in (alma.ee_site, alma.imu_site, *alma.foot_sites):
        assert alma_model.site(s).id >= 0
    assert alma_model.site(alma.ee_site).bodyid == alma_model.body(alma.ee_body).id


def test_missing_robot_file_names_the_file(alma, tmp_path):
    import dataclasses

    missing = dataclasses.replace(alma, mjcf=tmp_path / "nope.xml")
    with pytest.raises(ModelError, match="nope.xml"):
        build_model(missing)


def test_malformed_robot_file_names_the_file_and_mujocos_message(alma, tmp_path):
    import dataclasses

    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='sphere' size='x'/></body></worldbody></mujoco>")
    with pytest.raises(ModelError, match=r"bad\.xml.*") as info:
        build_model(dataclasses.replace(alma, mjcf=bad))
    assert "size" in str(info.value) or "number" in str(info.value)


def test_config_that_disagrees_with_the_mjcf_is_rejected(alma):
    import dataclasses

    wrong = dataclasses.replace(alma, stiffness=(81.0,) + alma.stiffness[1:])
    with pytest.raises(ModelError, match="kp of LF_HAA"):
        build_model(wrong)


def test_alma_stands_at_q_def(make_sim, alma):
    """From home with targets q_def the base settles and then holds its height within 2 cm
    over 2 s, all four feet on the ground."""
    sim = make_sim(num_worlds=2)
    settle = int(1.0 / sim.step_dt)
    hold = int(2.0 / sim.step_dt)
    for _ in range(settle):
        sim.step()
    settled = sim.qpos[:, 2].clone()
    heights, feet_down = [], []
    for _ in range(hold):
        sim.step()
        heights.append(sim.qpos[:, 2].clone())
        feet_down.append(sim.contact_forces("feet")[..., 2].abs() > 1.0)
    heights = torch.stack(heights)
    assert (heights - settled).abs().max() < 0.02
    assert torch.stack(feet_down).all()
    assert settled.min() > 0.45  # standing, not lying
    assert not sim.contact_forces("base").abs().sum() and not sim.contact_forces("knees").abs().sum()


@pytest.mark.parametrize("arm_targets", [(-3.688, -1.026, 2.155, 0.651, 0.618, -1.009), (1.0, -0.2, 1.0, 2.0, 1.2, 2.5)])
def test_saturated_arm_drives_move_instead_of_chattering(alma_model, arm_targets):
    """Targets far from home saturate the arm's PD torque. The joints must then move towards them:
    with too little inertia on a joint (below kv * timestep / 2) the clamped torque flips between
    +limit and -limit every substep and the joint stalls (the wrist did, with armature 0.02)."""
    m = alma_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    arm = slice(12, 18)
    d.ctrl[arm] = arm_targets
    limit = np.abs(m.actuator_forcerange[arm, 1])
    flips, prev, saturated = 0, np.zeros(6), 0
    for _ in range(int(3.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        force = d.actuator_force[arm]
        saturated += (np.abs(force) > 0.999 * limit).any()
        flips += int(torque_flips(force, prev, limit).sum())
        prev = force.copy()
    assert saturated > 5  # the targets did saturate the drives (14-16 substeps with the fix)
    assert flips == 0
    wrist = [m.joint(n).qposadr[0] for n in ("FA_ROT", "WRIST_1", "WRIST_2")]
    np.testing.assert_allclose(d.qpos[wrist], arm_targets[3:], atol=0.02)
