"""deploy.py: the exported policy alone on C MuJoCo, with an observation built from sensors."""

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from conftest import run_script

ROOT = Path(__file__).resolve().parents[1]


def sh(*args, cwd, env=None):
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600,
                          env=env)


@pytest.fixture(scope="module")
def exported(exported_flat_run):
    work, run_dir = exported_flat_run
    return work, run_dir / "exported" / "policy.pt"


def test_deploy_runs_the_exported_policy_without_the_training_stack(exported, tmp_path):
    work, policy = exported
    targets = tmp_path / "targets.yaml"
    targets.write_text("- {pos: [0.6, 0.0, 0.5], quat: [1, 0, 0, 0]}\n- {pos: [0.4, -0.3, 0.2], quat: [0, 0, 1, 0]}\n")
    report = tmp_path / "r.json"
    code = ("import sys; from wbpose.apps.deploy import main; main(sys.argv[1:]); "
            "bad = [m for m in sys.modules if m.startswith(('wbpose.envs', 'wbpose.managers', 'wbpose.sim', "
            "'mujoco_warp', 'warp', 'rsl_rl'))]; print('IMPORTED', bad)")
    out = sh("-c", code, f"policy={policy}", f"targets={targets}", "hold_s=1.0", f"report={report}", cwd=work)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "IMPORTED []" in out.stdout
    data = json.loads(report.read_text())
    assert data["targets"] == 2
    assert data["episode_targets"] == 0 and 0 <= data["fallen_targets"] <= 2  # a file: one run
    assert data["inference_latency_ms"]["mean"] > 0 and data["inference_latency_ms"]["p99"] >= data[
        "inference_latency_ms"]["mean"] * 0.5
    assert np.isfinite(data["position_error_window_cm"]["mean"])
    assert "inference latency" in out.stdout


def test_sampled_targets_and_bad_input(exported, tmp_path, monkeypatch):
    work, policy = exported
    run_script("deploy.py", f"policy={policy}", "num_targets=2", "hold_s=0.5", f"report={tmp_path / 'r.json'}", cwd=work)
    data = json.loads((tmp_path / "r.json").read_text())
    # sampled targets come in episodes as in training: 12 s / 4 s per command
    assert data["targets"] == 2 and data["episode_targets"] == 3
    per = data["per_command"]  # each target's errors, so that two runs pair up target by target
    assert per["world"] == [0, 0] and per["command"] == [0, 1] and len(per["fallen"]) == 2
    assert np.mean(per["pos_window_cm"]) == pytest.approx(data["position_error_window_cm"]["mean"])
    assert np.mean(per["rot_window_deg"]) == pytest.approx(data["orientation_error_window_deg"]["mean"])
    # the tail shares and the figures without fallen targets come from the same per-target errors
    pos = np.asarray(per["pos_window_cm"])
    assert data["position_tail"] == {"over_5cm": float((pos > 5).mean()), "over_20cm": float((pos > 20).mean())}
    standing = pos[~np.asarray(per["fallen"])]
    assert data["not_fallen"]["targets"] == len(standing)
    if len(standing):
        assert data["not_fallen"]["position_error_window_cm"]["mean"] == pytest.approx(standing.mean())
    # the same policy on the same seed: C MuJoCo and the policy are deterministic, so compare pairs
    # both targets with no difference; another seed is another protocol
    run_script("deploy.py", f"policy={policy}", "num_targets=2", "hold_s=0.5", f"report={tmp_path / 'r2.json'}",
               cwd=work)
    run_script("-m", "wbpose.tools.compare", f"a={tmp_path / 'r.json'}", f"b={tmp_path / 'r2.json'}",
               f"json={tmp_path / 'c.json'}", cwd=work)
    paired = json.loads((tmp_path / "c.json").read_text())
    assert (paired["evaluation"], paired["paired"], paired["only_a"], paired["only_b"]) == ("deploy", 2, 0, 0)
    assert paired["pos_window_cm"]["mean_difference"] == 0.0 and paired["rot_window_deg"]["mean_difference"] == 0.0
    other = dict(data, seed=1)
    (tmp_path / "r3.json").write_text(json.dumps(other))
    out = run_script("-m", "wbpose.tools.compare", f"a={tmp_path / 'r.json'}", f"b={tmp_path / 'r3.json'}", cwd=work,
                     check=False)
    assert out.returncode == 2 and "seed 0 against 1" in out.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {pos: [1, 2], quat: [1, 0, 0, 0]}\n")
    out = sh(ROOT / "deploy.py", "policy=nope.pt", cwd=work)  # the script: a one-line error, exit 2
    assert out.returncode == 2 and "policy file not found" in out.stderr and "Traceback" not in out.stderr
    from wbpose.errors import ConfigError
    from wbpose.apps.deploy import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for args, message in (([f"targets={bad}"], "malformed targets file"),
                          (["num_target=3"], "did you mean 'num_targets'"),
                          (["viewer=true", "num_targets=1"], "display")):
        with pytest.raises(ConfigError, match=message):
            main([f"policy={policy}", *args])


def test_bad_deploy_input_is_named_before_the_run(exported, tmp_path):
    from wbpose.errors import ConfigError
    from wbpose.apps.deploy import main

    _, policy = exported
    (tmp_path / "empty.yaml").write_text("[]\n")
    (tmp_path / "bare.xml").write_text("<mujoco><worldbody/></mujoco>\n")
    (tmp_path / "out").mkdir()
    stripped = tmp_path / "stripped" / "policy.pt"  # the TorchScript with a policy.json missing keys
    stripped.parent.mkdir()
    stripped.write_bytes(policy.read_bytes())
    meta = json.loads(policy.with_suffix(".json").read_text())
    stripped.with_suffix(".json").write_text(json.dumps({k: v for k, v in meta.items() if k not in ("sim_dt", "robot")}))
    other = tmp_path / "other" / "policy.pt"  # ... and one naming a robot there is none of
    other.parent.mkdir()
    other.write_bytes(policy.read_bytes())
    other.with_suffix(".json").write_text(json.dumps({**meta, "robot": "nope"}))
    walker = tmp_path / "walker" / "policy.pt"  # ... and one of another task's command
    walker.parent.mkdir()
    walker.write_bytes(policy.read_bytes())
    walker.with_suffix(".json").write_text(json.dumps({**{k: v for k, v in meta.items() if k != "keypoints"},
                                                       "task": "locomotion", "command": {"heading_command": True}}))
    for args, message in (([f"targets={tmp_path / 'empty.yaml'}"], "not a non-empty list"),
                          (["hold_s=0.01"], "shorter than one control step"),
                          (["seed=-1"], "seed must be >= 0"),
                          ([f"report={tmp_path / 'out'}"], "is a folder"),
                          ([f"mjcf={tmp_path / 'bare.xml'}"], "does not fit the policy"),
                          ([f"policy={stripped}"], "lacks robot, sim_dt"),
                          ([f"policy={other}"], "unknown robot 'nope'"),
                          ([f"policy={walker}"], "is of a policy of task 'locomotion': deploy.py runs pose-tracking "
                                                 "policies")):
        own = [] if any(a.startswith("policy=") for a in args) else [f"policy={policy}"]  # each key once
        with pytest.raises(ConfigError, match=message):
            main([*own, "num_targets=1", *args])


def test_the_deploy_robot_applies_the_leg_motor_model_of_policy_json(exported, alma):
    from wbpose.apps.deploy import Robot

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    robot = Robot(Path(alma.mjcf), meta)
    knee, elbow = alma.joint_names.index("RH_KFE"), alma.joint_names.index("SH_FLE")
    m, d = robot.model, robot.data
    d.qvel[m.jnt_dofadr[m.joint("RH_KFE").id]] = -6.0  # against a target far below: the drive is near its limit
    d.ctrl[robot.actuators] = d.qpos[robot.joint_qpos]
    d.ctrl[robot.actuators[knee]] -= 3.0
    d.ctrl[robot.actuators[elbow]] += 1.0
    robot.step()
    low, _ = alma.torque_limits(np.full(len(alma.dc_motor_joints), -6.0))
    assert d.actuator_force[robot.actuators[knee]] == pytest.approx(low[knee], abs=1e-3)
    assert low[knee] == pytest.approx(-24.0)
    assert d.actuator_force[robot.actuators[elbow]] == pytest.approx(meta["effort_limit"][elbow], abs=1e-3)


def test_contact_options_of_policy_json_reach_deploy_and_play(exported, alma, pose_env, monkeypatch):
    """A policy trained on other contacts than the MJCF's (env.sim.cone, impratio) carries them
    in policy.json; deploy's robot and play.py's env then use them, unless play is told others."""
    from types import SimpleNamespace

    from wbpose.apps.play import contact_overrides
    from wbpose.errors import ConfigError
    from wbpose.contacts import contact_options
    from wbpose.apps.deploy import Robot
    from wbpose.export import policy_metadata

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    assert "contact_options" not in meta  # trained on the MJCF's own
    monkeypatch.setattr(pose_env.cfg.sim, "cone", "elliptic")
    assert policy_metadata(pose_env, "pose_tracking_flat", None)["contact_options"] == {"cone": "elliptic"}
    mjcf_own = Robot(Path(alma.mjcf), meta).model.opt
    assert (mjcf_own.cone, mjcf_own.impratio) == (mujoco.mjtCone.mjCONE_PYRAMIDAL, 100.0)
    options = contact_options(SimpleNamespace(cone="elliptic", impratio=1.0))
    assert options == {"cone": "elliptic", "impratio": 1.0}
    assert contact_options(SimpleNamespace(cone=None, impratio=None)) == {}
    opt = Robot(Path(alma.mjcf), {**meta, "contact_options": options}).model.opt
    assert (opt.cone, opt.impratio) == (mujoco.mjtCone.mjCONE_ELLIPTIC, 1.0)
    for bad, message in (({"cone": "cubic"}, "unknown friction cone 'cubic'"), ({"impratio": 0}, "impratio"),
                         ({"cone_type": "elliptic"}, "cone_type")):
        with pytest.raises(ConfigError, match=message):
            Robot(Path(alma.mjcf), {**meta, "contact_options": bad})
    with_options = {"contact_options": options}
    assert contact_overrides(with_options, {}) == {"env.sim.cone": "elliptic", "env.sim.impratio": 1.0}
    assert contact_overrides(with_options, {"env.sim.impratio": 5.0}) == {}
    assert contact_overrides(meta, {}) == {}


def test_the_sensor_observation_equals_the_env_observation(pose_env, exported):
    from wbpose.apps.deploy import ObservationBuilder, Robot

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    env = pose_env
    env.set_training(False)
    torch.manual_seed(1)
    for _ in range(15):
        obs, *_ = env.step(torch.rand(4, 18) * 0.6 - 0.3)
    robot = Robot(Path(env.robot.mjcf), meta)
    build = ObservationBuilder(meta)
    cmd = env.command("ee_pose")
    for w in range(4):
        robot.data.qpos[:] = env.sim.qpos[w].double().numpy()
        robot.data.qvel[:] = env.sim.qvel[w].double().numpy()
        mujoco.mj_forward(robot.model, robot.data)
        mine = build(robot, env.action_manager.action[w].double().numpy(), cmd.target_keypoints_w[w].double().numpy())
        np.testing.assert_allclose(mine, obs["policy"][w].double().numpy(), atol=1e-5)


def test_the_deploy_integrator_follows_the_env_command_and_removes_a_settled_offset(pose_env, exported):
    from wbpose.apps.deploy import CommandIntegrator

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    integ_meta = meta["command"]["integrator"]
    assert integ_meta["gain"] == 0.0 and integ_meta["limit_m"] > 0  # exported from a run without it: off
    settings = {"gain": 1.5, "start_s": 0.11, "limit_m": 0.05, "max_error_m": 0.05}  # from the 6th step
    env = pose_env
    env.reset()
    cmd, s = env.command("ee_pose"), env.state
    saved = cmd.integral_gain, cmd.integral_start_s
    dt = env.step_dt
    try:
        cmd.integral_gain, cmd.integral_start_s = settings["gain"], settings["start_s"]
        cmd.set_targets(s.ee_pos_w + torch.tensor([[0.03, 0.0, 0.0], [0.0, 0.0, -0.04], [0.1, 0.0, 0.0], [0.0] * 3]),
                        s.ee_quat_w)
        target, current = cmd.target_keypoints_w[:2].double().numpy(), cmd.keypoints_w[:2].double().numpy()
        for _ in range(60):  # held still: the env's term and deploy's see the same errors
            cmd.update(dt)
        for w in range(2):
            one = CommandIntegrator(settings, dt)
            for step in range(60):
                one.update(target[w], current[w], (step + 1) * dt)
            np.testing.assert_allclose(one.observed(target[w]) - target[w], cmd.target_offset_w[w].double().numpy(),
                                       atol=1e-5)
            assert np.linalg.norm(one.offset, axis=1).max() > 0.01
    finally:
        cmd.integral_gain, cmd.integral_start_s = saved
        cmd.target_offset_w.zero_()
    # a toy loop that settles 2 cm short of what it observes (a proportional loop's sag): the
    # integrator asks for more until the real error is gone; without it the 2 cm stay
    target = np.array([[0.5, 0.0, 0.4]] * 3)
    for gain, left in ((0.0, 0.02), (1.0, 0.0)):
        loop = CommandIntegrator({**settings, "gain": gain}, 0.02)
        p = np.zeros((3, 3)) + target - np.array([0.0, 0.0, 0.03])
        loop.restart()
        for step in range(200):
            goal = loop.observed(target)
            p += 0.3 * (goal - np.array([0.0, 0.0, 0.02]) - p)
            loop.update(target, p, (step + 1) * 0.02)
        assert np.linalg.norm(target - p, axis=1).max() == pytest.approx(left, abs=2e-3)
    with pytest.raises(Exception, match="integral_gain must be >= 0"):
        CommandIntegrator(settings, 0.02, gain=-1.0)


def test_play_runs_an_exported_policy_with_the_integrator_of_its_policy_json(exported, tmp_path):
    from wbpose import tasks
    from wbpose.apps.play import integrator_overrides

    work, policy = exported
    settings = {"gain": 1.0, "start_s": 0.5, "limit_m": 0.04, "max_error_m": 0.06}
    task = tasks.get("pose_tracking_flat")
    key = "env.commands.ee_pose.params.integral_"
    assert integrator_overrides(task, {"command": {"integrator": settings}}, {}) == {
        key + "gain": 1.0, key + "start_s": 0.5, key + "limit": 0.04, key + "max_error": 0.06}
    assert integrator_overrides(task, {"command": {"integrator": settings}}, {key + "gain": 0.0}) == {}
    assert integrator_overrides(task, {}, {}) == {}
    with_it = tmp_path / "with" / "policy.pt"
    with_it.parent.mkdir()
    with_it.write_bytes(policy.read_bytes())
    meta = json.loads(policy.with_suffix(".json").read_text())
    meta["command"]["integrator"].update(settings)
    with_it.with_suffix(".json").write_text(json.dumps(meta))
    for extra, expect in (((), settings), ((key + "gain=0",), None)):
        run_script("play.py", f"policy={with_it}", "num_envs=2", "max_steps=5", "device=cpu",
                   f"report={tmp_path / 'r.json'}", *extra, cwd=work)
        assert json.loads((tmp_path / "r.json").read_text())["integrator"] == expect


def test_sampled_targets_are_drawn_per_ring_and_above_the_ground_as_in_training():
    from wbpose.targets import draw_targets
    from wbpose.utils.rings import NUM_BINS

    meta = json.loads((ROOT / "policies" / "pose_tracking_alma.json").read_text())
    cmd = meta["command"]
    free = draw_targets(meta, 4000, seed=3)
    rings = np.bincount([t["ring"] for t in free], minlength=NUM_BINS)
    nonempty = rings[rings > 0]
    # a ring uniformly, whatever its share of the workspace (the paper's rings hold 51 .. 2 %)
    assert len(nonempty) >= 4 and nonempty.min() > 0.7 * nonempty.mean()
    assert min(t["pos"][2] for t in free) < cmd["min_height"] - 0.6  # some fall below a standing base's ground
    base_height = 0.6
    checked = draw_targets(meta, 4000, seed=3, base_height=base_height)
    assert min(t["pos"][2] for t in checked) >= cmd["min_height"] - base_height
    # each target is its workspace pose moved by its body transform
    with np.load(ROOT / "tasks" / "pose_tracking" / "workspace_alma.npz") as f:
        ws = f["pos"]
    for t in checked[:20]:
        q = np.empty(4)
        mujoco.mju_euler2Quat(q, t["body_rpy"], "XYZ")
        moved = np.empty(3)
        mujoco.mju_rotVecQuat(moved, ws[t["workspace_index"]], q)
        assert np.allclose(t["pos"], t["body_offset"] + moved)


def test_the_transition_suite_moves_between_its_regions_and_reports_each_move(exported, tmp_path):
    from wbpose.apps.deploy import main
    from wbpose.targets import TRANSITION_REGIONS, TRANSITIONS
    from wbpose.errors import ConfigError

    work, policy = exported
    run_script("deploy.py", f"policy={policy}", "suite=transitions", "suite_moves=1", "hold_s=0.5",
               f"report={tmp_path / 'r.json'}", cwd=work)
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["suite"] == "transitions" and data["episode_targets"] == 2 and data["targets"] == 2 * len(TRANSITIONS)
    per = data["per_command"]
    assert per["label"][0::2] == ["start"] * len(TRANSITIONS)
    assert per["label"][1::2] == [f"{a}->{b}" for a, b in TRANSITIONS]
    moves = data["per_move"]
    assert list(moves) == [*per["label"][1::2], "all"] and moves["all"]["targets"] == len(TRANSITIONS)
    for i, name in enumerate(per["label"][1::2]):
        assert moves[name]["position_error_window_cm"]["mean"] == pytest.approx(per["pos_window_cm"][2 * i + 1])
    assert 0.0 <= data["arm_body_contact"]["mean_share"] <= 1.0
    assert len(per["arm_body_contact_share"]) == data["targets"]
    # the targets themselves: each episode's first in its move's start region, its second in the end one
    from wbpose.targets import transition_targets

    meta = json.loads(policy.with_suffix(".json").read_text())
    targets, labels = transition_targets(meta, 2, seed=0, base_height=0.6)
    for k, (a, b) in enumerate(TRANSITIONS):
        for e in range(2):
            first, second = targets[4 * k + 2 * e][0], targets[4 * k + 2 * e + 1][0]
            assert TRANSITION_REGIONS[a](first) and TRANSITION_REGIONS[b](second) and second[2] >= 0.08 - 0.6
    for args, message in ((["suite=transition"], "did you mean 'transitions'"),
                          (["suite=transitions", "suite_moves=0"], "suite_moves >= 1")):
        with pytest.raises(ConfigError, match=message):
            main([f"policy={policy}", *args])


def test_the_deploy_robot_sees_the_arm_on_the_body(exported, alma):
    from wbpose.apps.deploy import Robot

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    robot = Robot(alma.mjcf, meta)
    mujoco.mj_forward(robot.model, robot.data)
    assert not robot.arm_touches_body()  # standing at home: the arm is clear of the body
    # the shoulder flexed forward and down, the elbow folded: the forearm and flange in the trunk
    arm = [robot.joint_qpos[meta["joint_names"].index(j)] for j in ("SH_FLE", "EL_FLE")]
    robot.data.qpos[arm] = [1.6, 3.0]
    mujoco.mj_forward(robot.model, robot.data)
    assert robot.arm_touches_body()


def test_the_onnx_file_alone_deploys_as_the_torchscript_does(exported, tmp_path, monkeypatch):
    """policy=<policy.onnx>, copied away from its policy.json: the contract comes from its metadata
    and onnxruntime runs it; the errors are the TorchScript's on the same targets. Without
    onnxruntime the run is refused, naming what to install."""
    import shutil

    from wbpose.apps.deploy import main
    from wbpose.errors import ConfigError

    _, policy = exported
    alone = tmp_path / "alone" / "ALMA.onnx"
    alone.parent.mkdir()
    shutil.copy(policy.with_suffix(".onnx"), alone)
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "onnxruntime", None)  # an import of it fails
        with pytest.raises(ConfigError, match=r"\(an ONNX policy\) needs onnxruntime, which .*pip install -e '\.\[onnx\]'"):
            main([f"policy={alone}", "num_targets=1"])
    pytest.importorskip("onnxruntime", reason="the ONNX deploy target needs onnxruntime (the onnx extra)")
    reports = {}
    for name, path in (("pt", policy), ("onnx", alone)):
        reports[name] = tmp_path / f"{name}.json"
        main([f"policy={path}", "num_targets=2", "hold_s=1.0", f"report={reports[name]}"])
    pt, onnx = (json.loads(p.read_text()) for p in reports.values())
    assert onnx["policy"] == str(alone)
    assert onnx["per_command"]["pos_window_cm"] == pytest.approx(pt["per_command"]["pos_window_cm"], abs=0.05)
    assert onnx["per_command"]["rot_window_deg"] == pytest.approx(pt["per_command"]["rot_window_deg"], abs=0.2)
    (tmp_path / "bare.onnx").write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="not an ONNX model"):
        main([f"policy={tmp_path / 'bare.onnx'}"])


def test_a_fall_ends_its_episode_at_once_and_the_robot_stands_again(exported, tmp_path, alma):
    """Training's fall rule travels in policy.json (the trunk and the thighs on the ground); a
    policy that folds every joint falls within its first target, whose episode then ends: its
    later targets are skipped and the next episode starts standing."""
    from wbpose.apps.deploy import Robot, main

    _, policy = exported
    meta = json.loads(policy.with_suffix(".json").read_text())
    assert meta["fall"]["ground_contact_n"] == {"base": 1.0, **{f"{leg}_thigh": 1.0 for leg in ("LF", "RF", "LH", "RH")}}
    q_def, scale = np.array(meta["default_joint_pos"]), np.array(meta["action_scale"])

    def steps_to_fall(contract):
        robot = Robot(alma.mjcf, contract)
        robot.stand(q_def, 1.0)
        assert not robot.fell()  # standing
        robot.data.ctrl[robot.actuators] = q_def + 8.0 * scale  # every joint folded
        for step in range(200):
            for _ in range(4):
                robot.step()
            if robot.fell():
                return step, robot.tilt_deg()
        return None, robot.tilt_deg()

    by_contact, tilt = steps_to_fall(meta)
    by_tilt, _ = steps_to_fall({k: v for k, v in meta.items() if k != "fall"})
    assert by_contact is not None and tilt < 60.0  # a thigh on the ground, the base still far from 60 deg
    assert by_tilt is not None and by_tilt > by_contact

    class Fold(torch.nn.Module):
        def forward(self, obs):
            return torch.full((obs.shape[0], 18), 8.0)

    folding = tmp_path / "fold" / "policy.pt"
    folding.parent.mkdir()
    torch.jit.save(torch.jit.script(Fold()), str(folding))
    folding.with_suffix(".json").write_text(json.dumps({k: v for k, v in meta.items() if k != "policy_sha256"}))
    report = tmp_path / "fold.json"
    main([f"policy={folding}", "num_targets=6", "episode_targets=3", "hold_s=2.0", f"report={report}"])
    data = json.loads(report.read_text())
    assert data["fallen_targets"] == 2 and data["targets"] == 2 and data["skipped_targets"] == 4
    assert data["per_command"]["command"] == [0, 3] and data["per_command"]["fallen"] == [True, True]
    assert data["not_fallen"]["targets"] == 0
