"""The simulation core on Warp's CPU device: views, stepping, resets, per-world fields, health."""

import mujoco
import numpy as np
import pytest
import torch
import warp as wp

from wbpose.sim import BACKENDS, SimCfg, make_simulation, resolve_device, worlds_with


def test_torch_views_alias_warp_memory(make_sim):
    sim = make_sim(num_worlds=3)
    sim.qpos[1, 2] += 0.5  # lift world 1 through the torch view
    np.testing.assert_allclose(sim.data.qpos.numpy()[1, 2], sim.qpos[1, 2].item())
    sim.forward()
    base = sim.base_body_id
    xpos = sim.view("xpos")
    assert xpos[1, base, 2] - xpos[0, base, 2] == pytest.approx(0.5, abs=1e-5)


def test_a_torch_write_to_ctrl_drives_the_physics(make_sim, alma):
    sim = make_sim(num_worlds=2)
    j = alma.joint_names.index("SH_ROT")
    sim.ctrl[1, j] = 0.8
    for _ in range(60):
        sim.step()
    q = sim.qpos[:, sim.joint_qpos_slice()][:, j]
    assert abs(q[0].item()) < 0.02
    assert q[1].item() == pytest.approx(0.8, abs=0.05)


def test_step_advances_decimation_substeps_and_refreshes_poses(make_sim):
    sim = make_sim(num_worlds=2)
    t0 = sim.view("time").clone()
    sim.step()
    np.testing.assert_allclose(sim.view("time") - t0, sim.cfg.timestep * sim.cfg.decimation, rtol=1e-5)
    # poses are those of the current qpos (not of the last substep's start)
    xpos = sim.view("xpos")[:, sim.base_body_id].clone()
    np.testing.assert_allclose(xpos.numpy(), sim.qpos[:, :3].numpy(), atol=1e-6)


def test_masked_reset_changes_only_masked_worlds(make_sim, alma):
    sim = make_sim(num_worlds=4)
    sim.ctrl[:, 13] += 0.5  # move every arm away from home
    for _ in range(10):
        sim.step()
    before_q, before_v = sim.qpos.clone(), sim.qvel.clone()
    mask = worlds_with([0, 2], 4, sim.torch_device)
    sim.reset(mask)
    home = torch.as_tensor(sim.home_qpos, dtype=torch.float32)
    for w in (0, 2):
        np.testing.assert_allclose(sim.qpos[w].numpy(), home.numpy(), atol=1e-6)
        assert not sim.qvel[w].abs().any()
        np.testing.assert_allclose(sim.ctrl[w].numpy(), alma.default_joint_pos, atol=1e-6)
    for w in (1, 3):
        assert torch.equal(sim.qpos[w], before_q[w]) and torch.equal(sim.qvel[w], before_v[w])
        assert sim.ctrl[w, 13] == pytest.approx(alma.default_joint_pos[13] + 0.5)


def test_reset_to_given_states(make_sim):
    sim = make_sim(num_worlds=3)
    qpos = sim.qpos.clone()
    qpos[:, 0] = torch.tensor([1.0, 2.0, 3.0])
    sim.reset(worlds_with([1], 3, sim.torch_device), qpos=qpos)
    assert sim.qpos[:, 0].tolist() == [0.0, 2.0, 0.0]
    assert sim.view("xpos")[1, sim.base_body_id, 0].item() == pytest.approx(2.0)


def test_a_non_finite_world_is_reported_and_the_others_are_untouched(make_sim):
    sim = make_sim(num_worlds=3)
    start = torch.ones(3, dtype=torch.bool)
    steps = 5
    for _ in range(steps):
        sim.step()
    reference = sim.qpos.clone()
    sim.reset(start)
    sim.qvel[1, 8] = float("nan")
    for _ in range(steps):
        sim.step()
    bad = sim.unstable()
    assert bad.tolist() == [False, True, False]
    for w in (0, 2):
        np.testing.assert_allclose(sim.qpos[w].numpy(), reference[w].numpy(), atol=1e-5)
    sim.reset(bad)
    sim.step()
    assert not sim.unstable().any()


def test_a_diverging_world_is_unstable_before_it_turns_non_finite(make_sim):
    sim = make_sim(num_worlds=2)
    sim.qvel[0, 9] = 2.0 * sim.cfg.max_speed  # finite, but no drive or fall moves a joint so fast
    assert sim.unstable().tolist() == [True, False]
    assert not sim.nonfinite().any()


def test_a_base_thrown_faster_than_max_base_speed_is_unstable_a_joint_as_fast_is_not(make_sim):
    sim = make_sim(num_worlds=3)
    limit = sim.cfg.max_base_speed
    sim.qvel[0, 0:3] = torch.tensor([0.8, 0.0, 0.6]) * (1.01 * limit)  # thrown up and forward
    sim.qvel[1, 0:3] = torch.tensor([0.8, 0.0, 0.6]) * (0.99 * limit)
    sim.qvel[2, 12] = 1.5 * limit  # a joint, far under max_speed
    assert sim.unstable().tolist() == [True, False, False]


@pytest.mark.parametrize("backend", BACKENDS)
def test_leg_drives_follow_the_dc_motor_torque_speed_line(make_sim, alma, backend):
    """Each substep bounds a leg's torque by RobotCfg.torque_limits at the joint's speed; the arm
    keeps its constant clamp."""
    sim = make_sim(num_worlds=3, decimation=1, backend=backend)
    legs = alma.dc_motor_joints
    assert legs == tuple(range(12))
    knee, elbow = alma.joint_names.index("LF_KFE"), alma.joint_names.index("EL_FLE")
    speeds = [0.0, 6.0, 12.0]  # at rest, below and above the no-load speed of 7.5 rad/s
    dofs = sim.joint_qvel_slice()
    for w, v in enumerate(speeds):
        sim.qvel[w, dofs.start + knee] = v
        sim.ctrl[w, knee] += 3.0   # a target far ahead along +v: the drive pushes at its limit
        sim.ctrl[w, elbow] += 1.0
    sim.step()
    force = sim.view("actuator_force")
    low, high = alma.torque_limits(np.array([[v] * len(legs) for v in speeds]))
    expected = high[:, knee]
    assert expected.tolist() == pytest.approx([80.0, 24.0, 0.0])
    np.testing.assert_allclose(force[:, knee].numpy(), expected, atol=1e-3)
    assert low[2, knee] == pytest.approx(-80.0) and low[1, knee] == pytest.approx(-80.0)
    np.testing.assert_allclose(force[:, elbow].numpy(), alma.effort_limit[elbow], atol=1e-3)  # the plain clamp


def test_contact_overflow_is_reported_per_world(make_sim):
    sim = make_sim(num_worlds=2, nconmax=1)  # 4 feet on the ground need 4 contacts each
    sim.step()
    assert sim.overflowed().all()
    assert not sim.nonfinite().any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_heavier_ee_mass_in_one_world_makes_that_arm_sag_more(make_sim, alma, backend):
    sim = make_sim(num_worlds=2, backend=backend)
    ee = sim.ee_body_id
    mass = sim.model_field("body_mass")[0].clone().repeat(2, 1)
    inertia = sim.model_field("body_inertia")[0].clone().repeat(2, 1, 1)
    added = 3.0
    ratio = (mass[1, ee] + added) / mass[1, ee]
    mass[1, ee] += added
    inertia[1, ee] *= ratio
    sim.set_model_field("body_mass", mass)
    sim.set_model_field("body_inertia", inertia)
    assert sim.model_field("body_mass").shape[0] == 2
    assert sim.model_field("body_subtreemass")[1, 0] - sim.model_field("body_subtreemass")[0, 0] == pytest.approx(added, rel=1e-4)

    # reach forward so that gravity loads the shoulder; same targets in both worlds
    arm = slice(12, 18)
    targets = torch.tensor(alma.default_joint_pos)
    targets[arm] = torch.tensor([0.0, 1.0, 0.6, 0.0, 0.0, 0.0])
    sim.reset(torch.ones(2, dtype=torch.bool), ctrl=targets.expand(2, -1))
    for _ in range(50):
        sim.step()
    err = (sim.qpos[:, sim.joint_qpos_slice()] - sim.ctrl)[:, 13:15].abs().sum(1)
    ee_z = sim.view("site_xpos")[:, sim.ee_site_id, 2] - sim.qpos[:, 2]
    assert err[1] > err[0] + 0.01
    assert ee_z[1] < ee_z[0] - 0.005


def test_per_world_fields_can_be_batched_at_construction(make_sim):
    sim = make_sim(num_worlds=3, per_world_fields=("body_mass", "body_inertia"))
    assert sim.model_field("body_mass").shape[0] == 3
    assert sim.model_field("body_invweight0").shape[0] == 3
    sim.step()
    assert not sim.unstable().any()


def test_the_mujoco_backend_steps_what_mujoco_warp_steps(make_sim, alma):
    """C MuJoCo on the host and mujoco_warp from the same states, payloads and PD targets: the
    same physics to float32 rounding over a few steps (chaos takes over later), every field the
    library reads included, and each world its own EE mass."""
    sims = [make_sim(num_worlds=3, backend=b, per_world_fields=("body_mass", "body_inertia")) for b in BACKENDS]
    gen = torch.Generator().manual_seed(3)
    noise = torch.randn(5, 3, len(alma.joint_names), generator=gen) * 0.3
    for sim in sims:
        mass = sim.model_field("body_mass").clone()
        mass[:, sim.ee_body_id] += torch.tensor([0.0, 2.0, 4.0])
        sim.set_model_field("body_mass", mass)
        home = sim.ctrl.clone()
        for targets in noise:
            sim.ctrl.copy_(home + targets)
            sim.step()
    warp_sim, host = sims
    assert host.cfg.backend == "mujoco" and host._host is not None
    for name, atol in (("qpos", 1e-4), ("qvel", 5e-3), ("site_xpos", 1e-4), ("xquat", 1e-4), ("sensordata", 0.05),
                       ("actuator_force", 0.05), ("qacc", 0.1), ("time", 1e-6)):
        np.testing.assert_allclose(host.view(name).numpy(), warp_sim.view(name).numpy(), atol=atol, err_msg=name)
    ee_z = host.view("site_xpos")[:, host.ee_site_id, 2] - host.qpos[:, 2]
    assert ee_z[0] > ee_z[1] > ee_z[2]  # the payloads differ per world in C MuJoCo too
    assert not host.unstable().any()


def test_a_world_c_mujoco_resets_by_itself_is_unstable(make_sim, tmp_path, monkeypatch):
    """C MuJoCo puts a world with a bad state back to qpos0 and warns: the world is flagged
    (overflowed), so the env resets and counts it as it does a diverged mujoco_warp world."""
    monkeypatch.chdir(tmp_path)  # C MuJoCo logs its warnings to MUJOCO_LOG.TXT here
    sim = make_sim(num_worlds=3, backend="mujoco")
    sim.qvel[1, 8] = 1e11  # beyond C MuJoCo's mjMAXVAL: BADQVEL
    sim.step()
    assert sim.overflowed().tolist() == [False, True, False]
    assert sim.unstable().tolist() == [False, True, False]
    sim.reset(sim.unstable())
    sim.step()
    assert not sim.unstable().any()
    sim.qvel[2, 8] = 1e11  # the same thread's next bad world is flagged too
    sim.step()
    assert sim.unstable().tolist() == [False, False, True]


def test_the_friction_cone_and_impratio_reach_the_physics_and_bad_ones_are_clear_errors(make_sim):
    """env.sim.cone / env.sim.impratio replace the MJCF's (pyramidal, 100): the contacts the host
    backend solves are of the cone asked for (C MuJoCo: no kernels to compile for another cone)."""
    kinds = {}
    for cone in ("pyramidal", "elliptic"):
        sim = make_sim(num_worlds=1, backend="mujoco", cone=cone, impratio=1.0)
        for _ in range(3):
            sim.step()
        model, data = sim._host._models[0], sim._host._datas[0]
        assert model.opt.impratio == 1.0 and data.ncon >= 4  # standing on its feet
        kinds[cone] = {int(t) for t in data.efc_type[:data.nefc]}
        assert not sim.unstable().any()
    pyramid, ellipse = int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL), int(mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC)
    assert pyramid in kinds["pyramidal"] and ellipse not in kinds["pyramidal"]
    assert ellipse in kinds["elliptic"] and pyramid not in kinds["elliptic"]
    with pytest.raises(ValueError, match="unknown friction cone 'cubic'; choose from pyramidal, elliptic"):
        make_sim(num_worlds=1, cone="cubic")
    with pytest.raises(ValueError, match="impratio must be > 0"):
        make_sim(num_worlds=1, impratio=0.0)


def test_unknown_backend_or_a_gpu_for_the_host_backend_is_a_clear_error(alma):
    with pytest.raises(ValueError, match="unknown physics backend 'jax'; choose from warp, mujoco"):
        make_simulation(alma, SimCfg(backend="jax"), device="cpu")
    sim = make_simulation(alma, SimCfg(backend="mujoco"))  # no device: the host's
    assert sim.device == "cpu" and not sim.use_graph


def test_worlds_and_device_are_simulation_arguments_not_settings(alma, alma_model):
    """SimCfg holds the physics settings (env.sim's keys); how many worlds and where are the
    Simulation's arguments, which the env fills from num_envs and device. SimCfg also takes them
    as init-only values, which the arguments override."""
    import copy
    import dataclasses

    from wbpose.envs import EnvCfg
    from wbpose.sim import Simulation

    names = [f.name for f in dataclasses.fields(SimCfg)]
    assert not {"num_worlds", "device", "per_world_fields"} & set(names)
    assert names == ["timestep", "decimation", "nconmax", "njmax", "iterations", "ls_iterations", "cone",
                     "impratio", "max_speed", "max_base_speed", "broadphase", "backend", "threads", "compile_threads",
                     "cuda_graph", "graph_env_step"]
    assert type(EnvCfg().sim) is SimCfg
    sim = Simulation(copy.copy(alma_model), alma, SimCfg(decimation=2), num_worlds=3, device="cpu")
    assert (sim.num_worlds, sim.device, sim.step_dt) == (3, "cpu", pytest.approx(0.01))
    cfg = SimCfg(num_worlds=2, device="cpu", per_world_fields=("body_mass",))
    assert dataclasses.replace(cfg, decimation=1).num_worlds == 2  # init-only values survive a replace
    sim = Simulation(copy.copy(alma_model), alma, cfg)
    assert sim.num_worlds == 2 and "body_mass" in sim.batched_fields
    assert Simulation(copy.copy(alma_model), alma, cfg, num_worlds=4).num_worlds == 4


def test_the_env_sim_keys_have_no_worlds_or_device():
    from wbpose.config import apply_overrides, to_dict
    from wbpose.envs import EnvCfg

    cfg = EnvCfg()
    assert "num_worlds" not in to_dict(cfg)["sim"] and "device" not in to_dict(cfg)["sim"]
    for key in ("env.sim.num_worlds", "env.sim.device", "env.sim.per_world_fields"):
        with pytest.raises(Exception, match=f"unknown config key '{key}'"):
            apply_overrides({"env": cfg}, {key: 8})
    apply_overrides({"env": cfg}, {"env.sim.decimation": 2, "env.sim.backend": "mujoco"})
    assert (cfg.sim.decimation, cfg.sim.backend) == (2, "mujoco")


def test_unknown_device_lists_the_valid_choices():
    with pytest.raises(ValueError, match="valid choices: .*cpu"):
        resolve_device("tpu")
    assert resolve_device("cpu") == "cpu"


def test_unknown_per_world_field_is_a_clear_error(alma):
    with pytest.raises(ValueError, match="per_world_fields"):
        make_simulation(alma, num_worlds=2, device="cpu", per_world_fields=("nq",))


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA graphs need a GPU (run on the device machine)")
def test_cuda_graph_step_matches_plain_calls(alma):
    graphed = make_simulation(alma, SimCfg(cuda_graph=True), num_worlds=8, device="cuda")
    plain = make_simulation(alma, SimCfg(cuda_graph=False), num_worlds=8, device="cuda")
    for sim in (graphed, plain):
        sim.qpos[:, 2] += 1.0  # in the air: no contacts, so no contact-order noise between the two
        sim.ctrl[:, 13] += 0.3
    for _ in range(10):
        graphed.step()
        plain.step()
    assert graphed._graphs  # the step really ran as a graph
    torch.testing.assert_close(graphed.qpos, plain.qpos, atol=1e-5, rtol=0)
    graphed.reset(worlds_with([1, 5], 8, graphed.torch_device))
    assert torch.allclose(graphed.qpos[1], torch.as_tensor(graphed.home_qpos, dtype=torch.float32, device="cuda"))


@pytest.mark.parametrize("backend", ["warp", "mujoco"])
def test_the_arm_on_the_body_is_seen_per_world(make_sim, alma_model, backend):
    """World 1 has its forearm folded into the trunk (shoulder flexed, elbow folded), worlds 0 and
    2 stand at home: only world 1 reports arm-body contact, on both backends."""
    sim = make_sim(3, backend=backend)
    sim.arm_body_contact()  # the mujoco backend records from the next step on
    qpos = sim.home_qpos_t.expand(3, -1).clone()
    for joint, value in (("SH_FLE", 1.6), ("EL_FLE", 3.0)):
        qpos[1, int(alma_model.jnt_qposadr[alma_model.joint(joint).id])] = value
    sim.reset(torch.ones(3, dtype=torch.bool), qpos=qpos, ctrl=qpos[:, sim.joint_qpos_slice()])
    sim.step()
    assert sim.arm_body_contact().tolist() == [False, True, False]
    sim.reset(torch.ones(3, dtype=torch.bool))
    sim.step()
    assert not sim.arm_body_contact().any()


def test_every_broadphase_finds_the_same_contacts(make_sim, alma_model):
    """env.sim.broadphase changes how candidate pairs are searched, not which collide: the robot
    with its forearm in the trunk (arm-body contacts beside the feet's) steps alike with each."""
    import mujoco_warp as mjw

    from wbpose.sim import BROADPHASES

    finals = {}
    for broadphase in BROADPHASES:
        sim = make_sim(2, broadphase=broadphase)
        if broadphase != "auto":
            assert sim.model.opt.broadphase == mjw.BroadphaseType[broadphase.upper()]
        qpos = sim.home_qpos_t.expand(2, -1).clone()
        for joint, value in (("SH_FLE", 1.6), ("EL_FLE", 3.0)):
            qpos[1, int(alma_model.jnt_qposadr[alma_model.joint(joint).id])] = value
        sim.reset(torch.ones(2, dtype=torch.bool), qpos=qpos, ctrl=qpos[:, sim.joint_qpos_slice()])
        for _ in range(5):
            sim.step()
        assert sim.arm_body_contact().tolist() == [False, True]
        finals[broadphase] = (int(sim.data.nacon.numpy()[0]), sim.qpos.clone())
    counts = {b: n for b, (n, _) in finals.items()}
    assert len(set(counts.values())) == 1 and counts["auto"] > 8, counts  # feet and arm contacts in both worlds
    for broadphase, (_, qpos) in finals.items():
        torch.testing.assert_close(qpos, finals["auto"][1], atol=1e-4, rtol=0, msg=broadphase)
    with pytest.raises(ValueError, match="unknown broadphase 'bvh'; choose from auto, nxn, sap_tile, sap_segmented"):
        make_sim(1, broadphase="bvh")


@wp.kernel
def _add_one(a: wp.array(dtype=float)):
    a[wp.tid()] += 1.0


@wp.kernel
def _double(a: wp.array(dtype=float)):
    a[wp.tid()] *= 2.0


@wp.kernel(module="unique")
def _empty(a: wp.array(dtype=float)):
    a[0] = 0.0


def _warp_arrays(obj, prefix="", seen=None) -> dict:
    """Every Warp array reachable through the attributes of ``obj`` (mujoco_warp's Data nests
    its contacts and constraints in structs), by dotted name."""
    seen = set() if seen is None else seen
    found = {}
    for name, value in vars(obj).items():
        if isinstance(value, wp.array):
            found[prefix + name] = value
        elif hasattr(value, "__dict__") and id(value) not in seen and not callable(value):
            seen.add(id(value))
            found.update(_warp_arrays(value, f"{prefix}{name}.", seen))
    return found


def test_a_dry_run_records_every_launch_and_changes_no_array():
    from wbpose.sim import precompile

    a = wp.array([1.0, 2.0], dtype=float, device="cpu")
    b = wp.zeros(2, dtype=float, device="cpu")
    total = wp.zeros(2, dtype=float, device="cpu")
    flag = wp.array([1], dtype=int, device="cpu")  # a real capture_while would loop until it is 0
    originals = {name: getattr(wp, name) for name in ("launch", "launch_tiled", "capture_while", "capture_if",
                                                      "capture_launch", "copy", "get_suggested_block_size")}
    originals.update({f"array.{n}": getattr(wp.array, n) for n in ("zero_", "fill_", "assign")})
    originals.update({f"utils.{n}": getattr(wp.utils, n) for n in ("array_scan", "radix_sort_pairs")})

    def fn():
        wp.launch(_add_one, dim=2, inputs=[a])
        wp.launch(_empty, dim=(2, 0), inputs=[a])  # no thread: Warp loads nothing for it
        b.zero_()
        a.fill_(7.0)
        wp.copy(b, a)
        wp.utils.array_scan(a, total, True)
        wp.capture_while(flag, while_body=lambda: wp.launch(_double, dim=2, inputs=[a]))
        size, _ = wp.get_suggested_block_size(_double)
        wp.capture_if(flag, on_true=lambda: wp.launch_tiled(_add_one, dim=[2], inputs=[a], block_dim=size // 2))

    found = precompile.launched_modules(fn)
    # the plain launches at Warp's default block size, the tiled one at the size it asked for
    assert {(m.name, bd) for m, bd in found} == {(_add_one.module.name, 256), (_add_one.module.name, 128)}
    assert _double.module is _add_one.module  # one Python module, one Warp module
    np.testing.assert_array_equal(a.numpy(), [1.0, 2.0])
    np.testing.assert_array_equal(b.numpy(), [0.0, 0.0])
    np.testing.assert_array_equal(total.numpy(), [0.0, 0.0])
    now = {name: getattr(wp, name) for name in originals if "." not in name}
    now.update({f"array.{n}": getattr(wp.array, n) for n in ("zero_", "fill_", "assign")})
    now.update({f"utils.{n}": getattr(wp.utils, n) for n in ("array_scan", "radix_sort_pairs")})
    assert all(now[k] is v for k, v in originals.items())  # every patch undone
    wp.launch(_add_one, dim=2, inputs=[a])  # the real launches are back after the dry run
    np.testing.assert_array_equal(a.numpy(), [2.0, 3.0])


@pytest.mark.parametrize("broadphase", ["nxn", "sap_segmented"])
def test_the_physics_step_precompiles_its_modules_without_touching_the_state(make_sim, broadphase):
    import warnings

    from wbpose.sim.precompile import launched_modules, precompile

    sim = make_sim(num_worlds=2, compile_threads=1, broadphase=broadphase)
    sim.ctrl[:, 13] += 0.5
    sim.step()
    arrays = _warp_arrays(sim.data)
    assert any("." in k for k in arrays)  # the nested structs are looked into
    before = {k: v.numpy().copy() for k, v in arrays.items()}
    found = launched_modules(sim._step_fn)
    names = {m.name for m, _ in found}
    assert "wbpose.sim.simulation" in names  # the DC-motor limits
    assert any(n.startswith("mujoco_warp") for n in names)
    for k, v in arrays.items():
        np.testing.assert_array_equal(v.numpy(), before[k], err_msg=k)
    # the step goes the same with the modules compiled side by side first as without
    a, b = make_sim(num_worlds=2, compile_threads=1, broadphase=broadphase), make_sim(
        num_worlds=2, compile_threads=2, broadphase=broadphase)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a dry run that failed would only warn
        assert precompile(b._step_fn, "cpu", workers=2) == len(found)  # (module, block size) pairs
        for sim in (a, b):
            sim.ctrl[:, 13] += 0.5
            for _ in range(5):
                sim.step()
    assert torch.equal(a.qpos, b.qpos) and torch.equal(a.qvel, b.qvel)


def test_modules_of_different_block_sizes_compile_side_by_side(monkeypatch):
    import threading

    from wbpose.sim import precompile

    class Module:
        def __init__(self, name):
            self.name = name

    big, other = Module("convex"), Module("narrowphase")
    # both first loads must be under way at once to pass the barrier: loading a group of one
    # block size after another would leave each waiting alone until the timeout
    barrier, calls, lock = threading.Barrier(2, timeout=10), [], threading.Lock()

    def force_load(device, modules, block_dim, max_workers):
        (module,) = modules
        with lock:
            calls.append((module.name, block_dim, threading.get_ident(), max_workers))
            first = sum(c[0] == module.name for c in calls) == 1
        if first:
            barrier.wait()

    monkeypatch.setattr(wp, "force_load", force_load)
    assert precompile.compile_modules([(big, 64), (other, 256), (big, 256)], "cpu", workers=2) == 3
    assert sorted(c[:2] for c in calls) == [("convex", 64), ("convex", 256), ("narrowphase", 256)]
    # a module's sizes one after another in one thread, each load serial within itself
    assert len({c[2] for c in calls if c[0] == "convex"}) == 1 and {c[3] for c in calls} == {0}
    assert [c[1] for c in calls if c[0] == "convex"] == [64, 256]


def test_a_function_the_dry_run_cannot_walk_is_left_to_compile_at_its_launches(monkeypatch):
    from wbpose.sim.precompile import precompile

    a = wp.zeros(2, dtype=float, device="cpu")

    def reads_the_device():  # a host read of a launch's result: nothing to read in a dry run
        wp.launch(_add_one, dim=2, inputs=[a])
        if a.numpy()[0] != 1.0:
            raise RuntimeError("the launch did not run")

    with pytest.warns(RuntimeWarning, match="not precompiled \\(RuntimeError: the launch did not run\\)"):
        assert precompile(reads_the_device, "cpu", workers=2) == 0
    reads_the_device()  # the real launches are back
    assert precompile(reads_the_device, "cpu", workers=1) == 0  # one thread: nothing to do side by side

    def load_fails(**kwargs):
        raise RuntimeError("no compiler")

    monkeypatch.setattr(wp, "force_load", load_fails)
    with pytest.warns(RuntimeWarning, match="not precompiled \\(RuntimeError: no compiler\\)"):
        assert precompile(lambda: wp.launch(_add_one, dim=2, inputs=[a]), "cpu", workers=2) == 0
