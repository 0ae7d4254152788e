"""The generic MDP terms (wbpose.envs.mdp) and the task configs built on them: the generic
package needs no task, and the pose-tracking configs resolve to the recorded ones
(tests/fixtures/pose_tracking_env_cfg.json: the resolved config of both tasks as
``wbpose.config.to_dict`` writes it, with the terms' functions by their task-package names,
which resolve to the same objects), so that a change of the defaults is a deliberate one."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from wbpose import tasks
from wbpose.config import apply_overrides, flatten, resolve_callable, to_dict
from wbpose.terrains import PRIMITIVE_TYPES

FIXTURE = Path(__file__).parent / "fixtures" / "pose_tracking_env_cfg.json"
RUN_PARAMS = Path(__file__).resolve().parents[1] / "policies" / "runs" / "pose_tracking" / "2026-12-15_17-02-29" / "params"


@pytest.mark.slow
def test_the_generic_mdp_imports_no_task():
    code = ("import sys\n"
            "from wbpose.envs import mdp\n"
            "import wbpose.envs.mdp.events, wbpose.envs.mdp.observations, wbpose.envs.mdp.rewards, "
            "wbpose.envs.mdp.terminations\n"
            "print(sorted(m for m in sys.modules if m == 'wbpose.tasks' or m.startswith('wbpose.tasks.')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().replace("'", '"')) == []


def test_the_task_mdp_re_exports_the_generic_terms():
    from wbpose.envs import mdp as generic
    from wbpose.tasks.pose_tracking import mdp

    for name in generic.__all__:
        assert getattr(mdp, name) is getattr(generic, name), name
    assert mdp.joint_torque_l2.__module__ == "wbpose.envs.mdp.rewards"
    assert mdp.keypoint_tracking.__module__ == "wbpose.tasks.pose_tracking.mdp.rewards"


@pytest.mark.parametrize("task", ["pose_tracking", "pose_tracking_flat"])
def test_the_resolved_env_config_is_the_one_before_the_generic_terms_moved(task):
    """Every key, in order, with the same value; a term's function may now live in
    wbpose.envs.mdp, but its old name resolves to the very object the config holds."""
    before = flatten(json.loads(FIXTURE.read_text())[task])
    now = flatten(json.loads(json.dumps(to_dict(tasks.get(task).env_cfg()))))
    # TerrainCfg's geometry fields, which the fixture does not hold: their defaults build the
    # terrain as one height field, as the fixture's config did
    assert now.pop("scene.terrain.geometry", "heightfield") == "heightfield"
    assert now.pop("scene.terrain.primitive_types", None) in (None, list(PRIMITIVE_TYPES))
    assert now.pop("sim.broadphase") == "auto"  # mujoco_warp's own choice, as the fixture's config had
    assert now.pop("sim.compile_threads") == 0  # how the kernels compile, not what they compute
    assert now.pop("events.reset_robot.params.walked", True) is True  # ResetFromDataset's default, now declared
    # a reward term added since, off (weight 0: never evaluated, so the rewards are the fixture's)
    added = {k: now.pop(k) for k in [k for k in now if k.startswith("rewards.arm_body_contact.")]}
    assert added.pop("rewards.arm_body_contact.weight") == 0.0 and added
    assert list(now) == list(before)
    for key, value in before.items():
        if key.endswith(".func"):
            assert resolve_callable(value) is resolve_callable(now[key]), key
        else:
            assert now[key] == value, key


def test_the_flat_variant_only_overrides_ground_reset_and_terrain_curriculum():
    rough = flatten(to_dict(tasks.get("pose_tracking").env_cfg()))
    flat = flatten(to_dict(tasks.get("pose_tracking_flat").env_cfg()))
    changed = {k.split(".")[0] + "." + k.split(".")[1] for k in set(rough) ^ set(flat)}
    changed |= {".".join(k.split(".")[:2]) for k in set(rough) & set(flat) if rough[k] != flat[k]}
    assert changed == {"scene.terrain", "events.reset_robot", "curriculum.terrain_levels"}


def test_a_kept_runs_params_load_onto_the_task_with_the_same_term_objects():
    """params/env.yaml of an existing run names the terms by their former module
    (wbpose.tasks.pose_tracking.mdp.rewards:joint_torque_l2): they resolve to the task's own."""
    data = yaml.safe_load((RUN_PARAMS / "env.yaml").read_text())
    assert "wbpose.tasks.pose_tracking.mdp.rewards:joint_torque_l2" in (RUN_PARAMS / "env.yaml").read_text()
    cfg, fresh = tasks.get("pose_tracking").env_cfg(), tasks.get("pose_tracking").env_cfg()
    apply_overrides({"env": cfg}, {"+" + k: v for k, v in flatten({"env": data}).items()})
    for manager in ("rewards", "terminations", "events", "curriculum", "commands"):
        assert list(getattr(cfg, manager)) == list(getattr(fresh, manager))
        for name, term in getattr(cfg, manager).items():
            assert term.func is getattr(fresh, manager)[name].func, (manager, name)
    for group in ("policy", "critic"):
        terms, fresh_terms = cfg.observations[group].terms, fresh.observations[group].terms
        assert list(terms) == list(fresh_terms)
        assert all(terms[n].func is fresh_terms[n].func for n in terms)


def test_initial_leg_joints_takes_the_leg_count_from_the_robot(pose_env):
    import torch

    from wbpose.envs.mdp import initial_leg_joints

    env = pose_env
    legs = len(env.robot.leg_joint_names)
    assert legs == 12
    torch.testing.assert_close(initial_leg_joints(env), initial_leg_joints(env, num_leg_joints=legs))
    assert initial_leg_joints(env, std=1e3, num_leg_joints=3).max() <= 3.0


def test_the_flat_variant_survives_dataclasses_replace_and_leaves_its_original_alone():
    import dataclasses

    from wbpose.tasks.pose_tracking.env_cfg import PoseTrackingEnvCfg
    from wbpose.tasks.pose_tracking.flat_env_cfg import PoseTrackingFlatEnvCfg

    flat = PoseTrackingFlatEnvCfg()
    copy = dataclasses.replace(flat, seed=flat.seed + 1)
    assert copy.seed == flat.seed + 1 and copy.scene.terrain is None and "terrain_levels" not in copy.curriculum
    rough = PoseTrackingEnvCfg()
    dataclasses.replace(rough, seed=1)
    PoseTrackingFlatEnvCfg(scene=rough.scene, events=rough.events)  # the rough task's own objects
    assert rough.scene.terrain is not None and rough.events["reset_robot"].func.__name__ == "ResetFromDataset"


def _robot_env(num_worlds: int = 3):
    """An env of nothing but ALMA's config and a state the test writes: enough for terms that read
    only joint quantities, with no simulation."""
    from types import SimpleNamespace

    import torch

    from wbpose.robots import get

    robot = get("alma")
    n = robot.num_joints
    lower = torch.linspace(-1.0, -0.5, n)
    upper = torch.linspace(1.0, 3.5, n)
    state = SimpleNamespace(joint_vel=torch.zeros(num_worlds, n), joint_pos=torch.zeros(num_worlds, n),
                            joint_lower=lower, joint_upper=upper)
    return SimpleNamespace(robot=robot, device="cpu", state=state)


def test_joint_vel_l2_sums_only_the_joints_it_names():
    import torch

    from wbpose.envs.mdp import JointVelL2

    env = _robot_env()
    arm = env.robot.arm_joint_names
    env.state.joint_vel[0, 0] = 10.0  # a leg joint
    env.state.joint_vel[1, env.robot.joint_names.index(arm[1])] = 3.0
    env.state.joint_vel[2, -1] = -2.0
    assert JointVelL2(env, joints=arm)(env).tolist() == [0.0, 9.0, 4.0]
    assert JointVelL2(env)(env).tolist() == [100.0, 9.0, 4.0]
    assert torch.equal(JointVelL2(env, joints=tuple(env.robot.joint_names))(env), torch.tensor([100.0, 9.0, 4.0]))
    assert JointVelL2(env, joints=("LF_HAA",))(env).tolist() == [100.0, 0.0, 0.0]


def test_joint_pos_limits_costs_the_distance_past_the_soft_range_and_nothing_inside_it():
    import pytest

    from wbpose.envs.mdp import JointPosLimits

    env = _robot_env()
    names = env.robot.joint_names
    j = names.index("WRIST_1")
    lo, hi = env.state.joint_lower[j].item(), env.state.joint_upper[j].item()
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    env.state.joint_pos[:, j] = mid  # world 0 at the middle
    env.state.joint_pos[1, j] = hi  # on its upper stop: past the 0.9 soft range by 0.1 x half
    env.state.joint_pos[2, j] = mid - 0.85 * half  # inside the soft range
    env.state.joint_pos[2, 0] = 50.0  # a leg joint far out: not one of the named
    term = JointPosLimits(env, joints=("WRIST_1",))
    assert term(env).tolist() == pytest.approx([0.0, 0.1 * half, 0.0])
    assert JointPosLimits(env, joints=("WRIST_1",), soft_ratio=1.0)(env).tolist() == pytest.approx([0.0, 0.0, 0.0])
    everyone = JointPosLimits(env)(env)
    assert everyone[2].item() > 40.0 and everyone[1].item() == pytest.approx(term(env)[1].item())


def test_joint_torque_limits_costs_torque_past_the_soft_share_of_what_the_drive_gives_at_its_speed():
    import pytest
    import torch

    from wbpose.envs.mdp import JointTorqueLimits

    env = _robot_env()
    robot, names = env.robot, env.robot.joint_names
    env.state.joint_torque = torch.zeros(3, robot.num_joints)
    knee, wrist = names.index("LF_KFE"), names.index("WRIST_1")
    assert robot.saturation_effort[knee] > 0 and not robot.saturation_effort[wrist]  # a DC motor and a plain clamp
    eff, sat, vlim = robot.effort_limit[knee], robot.saturation_effort[knee], robot.velocity_limit[knee]
    env.state.joint_torque[0, knee] = 0.5 * eff  # standing still, half its limit: no cost
    env.state.joint_torque[1, knee] = eff  # at its limit at rest: 0.1 of the limit past 0.9 of it
    # at half its top speed the DC line leaves min(sat * 0.5, eff); 0.9 of that is the start of the cost
    env.state.joint_vel[2, knee] = 0.5 * vlim
    high = min(sat * 0.5, eff)
    env.state.joint_torque[2, knee] = high
    env.state.joint_torque[2, wrist] = -robot.effort_limit[wrist]  # the wrist on its negative limit
    legs = JointTorqueLimits(env, joints=("LF_KFE",))
    assert legs(env).tolist() == pytest.approx([0.0, 0.1, 0.1 * high / eff], abs=1e-6)
    both = JointTorqueLimits(env, joints=("LF_KFE", "WRIST_1"))(env)
    assert both[2].item() == pytest.approx(0.1 * high / eff + 0.1, abs=1e-6)
    assert JointTorqueLimits(env, soft_ratio=1.0)(env).tolist() == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


def test_joint_names_may_be_regular_expressions_matched_in_the_robots_order():
    import pytest

    from wbpose.managers.base import TermConfigError, joint_indices

    env = _robot_env()
    names = list(env.robot.joint_names)
    haa = joint_indices(env.robot, (".*_HAA",), "joints")
    assert [names[i] for i in haa] == ["LF_HAA", "RF_HAA", "LH_HAA", "RH_HAA"]
    # entry by entry: an exact name where it stands, a pattern's matches in the robot's order
    mixed = joint_indices(env.robot, ("WRIST_2", "SH_.*", "LF_KFE"), "joints")
    assert [names[i] for i in mixed] == ["WRIST_2", "SH_ROT", "SH_FLE", "LF_KFE"]
    assert joint_indices(env.robot, (".*",), "joints") == list(range(len(names)))
    with pytest.raises(TermConfigError, match=r"joints: unknown joint '.\*_HAB'.*a regular expression matches whole"):
        joint_indices(env.robot, (".*_HAB",), "joints")
    with pytest.raises(TermConfigError, match="joints: unknown joint 'HAA'"):  # whole names, not a search
        joint_indices(env.robot, ("HAA",), "joints")
    with pytest.raises(TermConfigError, match="joints: names some joints twice: LF_HAA"):
        joint_indices(env.robot, ("LF_HAA", ".*_HAA"), "joints")


def test_a_joint_term_refuses_an_unknown_joint_with_the_closest_name():
    import pytest

    from wbpose.envs.mdp import JointVelL2
    from wbpose.managers.base import Term, TermConfigError
    from wbpose.managers.terms import RewardTermCfg

    env = _robot_env()
    with pytest.raises(TermConfigError, match=r"term 'arm_speed' \(JointVelL2\): joints: unknown joint 'WRIST1'.*WRIST_1"):
        Term("arm_speed", RewardTermCfg(JointVelL2, weight=-1.0, params={"joints": ("SH_ROT", "WRIST1")}), env)


def test_the_joint_terms_join_a_task_from_the_command_line():
    import pytest

    from wbpose.cli import parse_overrides
    from wbpose.config import ConfigError, apply_overrides, check_bounds
    from wbpose.envs.mdp import JointPosLimits

    cfg = tasks.get("pose_tracking").env_cfg()
    added = ["+env.rewards.wrist_stops.func=wbpose.envs.mdp:JointPosLimits", "+env.rewards.wrist_stops.weight=-2.0"]
    apply_overrides({"env": cfg}, parse_overrides([*added, "+env.rewards.wrist_stops.params.joints=[WRIST_1,FA_ROT]",
                                                   "+env.rewards.wrist_stops.params.soft_ratio=0.8"]))
    term = cfg.rewards["wrist_stops"]
    assert term.func is JointPosLimits and term.weight == -2.0
    assert tuple(term.params["joints"]) == ("WRIST_1", "FA_ROT") and term.params["soft_ratio"] == 0.8
    bad = tasks.get("pose_tracking").env_cfg()
    apply_overrides({"env": bad}, parse_overrides([*added, "+env.rewards.wrist_stops.params.soft_ratio=1.5"]))
    with pytest.raises(ConfigError, match=r"rewards\.wrist_stops\.params\.soft_ratio=1\.5: must be in \(0, 1\]"):
        check_bounds(bad)
