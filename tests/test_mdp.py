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
