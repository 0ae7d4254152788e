"""play.py's rollout aids: the pose markers the viewer and videos draw, world 0 copied into C
MuJoCo, and progress lines."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch


def test_the_markers_are_the_target_and_ee_frames_of_world_zero(pose_env):
    from wbpose.apps.media import add_pose_markers, copy_world_zero
    from wbpose.utils.math import quat_apply

    pose_env.reset()
    data = mujoco.MjData(pose_env.sim.mjm)
    copy_world_zero(pose_env, data)
    np.testing.assert_allclose(data.qpos, pose_env.sim.qpos[0].double().numpy(), atol=1e-6)
    scene = mujoco.MjvScene(pose_env.sim.mjm, maxgeom=20)
    add_pose_markers(scene, pose_env, axis_length=0.1)
    assert scene.ngeom == 8  # per pose a sphere and three axes
    cmd = pose_env.command_manager.primary
    for first, (pos, quat) in ((0, (cmd.target_pos_w[0], cmd.target_quat_w[0])),
                               (4, (pose_env.state.ee_pos_w[0], pose_env.state.ee_quat_w[0]))):
        np.testing.assert_allclose(scene.geoms[first].pos, pos.double().numpy(), atol=1e-5)
        axes = quat_apply(quat.expand(3, 4), torch.eye(3)).double().numpy()
        for k in range(3):  # each axis a capsule from the origin, its centre half way along
            np.testing.assert_allclose(scene.geoms[first + 1 + k].pos, pos.double().numpy() + 0.05 * axes[k], atol=1e-5)
    small = mujoco.MjvScene(pose_env.sim.mjm, maxgeom=3)
    add_pose_markers(small, pose_env)
    assert small.ngeom == 3  # as far as the scene has room


@pytest.mark.parametrize("progress_s", [0.0, 1e-9])
def test_a_long_rollout_says_how_far_it_is(pose_env, capsys, progress_s):
    from wbpose.apps.play import rollout

    pose_env.reset()
    act = lambda obs: torch.zeros(pose_env.num_envs, pose_env.num_actions)  # noqa: E731
    rollout(pose_env, act, episodes=1, max_steps=3, progress_s=progress_s)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "of at most 3" in ln]
    assert len(lines) == (3 if progress_s else 0)
    if progress_s:
        assert lines[-1].split(": ", 1)[1].startswith("step 3 of at most 3, 0 of 4 episodes")


ANALYSIS = sorted((Path(__file__).resolve().parents[1] / "scripts" / "analysis").glob("*.py"))
BAD_INPUT = {  # each script's first argument gone wrong: a number that is none, a file that is not there
    "deploy_parity": ["compare", "play=nowhere.json", "deploy=nowhere.json"],
    "diagnose_tail": ["nope"],
    "drive_chatter": ["0.1", "wide"],
    "errors_by_target": ["nowhere.json"],
    "oracle_reach": ["many"],
    "probe_policy": ["tail", "num_envs=many"],
    "rerun_from_reset": ["nowhere.json"],
    "reward_terms": ["loud"],
}


@pytest.mark.parametrize("path", ANALYSIS, ids=lambda p: p.stem)
def test_every_analysis_script_has_help_and_refuses_bad_input_in_one_line(path, capsys, monkeypatch):
    import importlib.util
    import sys

    from wbpose.cli import run

    spec = importlib.util.spec_from_file_location(f"analysis_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # where the help text is looked up, as for __main__
    monkeypatch.syspath_prepend(str(path.parent))  # a script imports its neighbours, as when run from there
    spec.loader.exec_module(module)
    entry = getattr(module, "cli", None) or module.main
    assert path.stem in BAD_INPUT, f"{path.name}: add its bad input to BAD_INPUT"
    assert f"sys.exit(run({entry.__name__}))" in path.read_text()  # what the command line goes through
    assert run(entry, ["--help"]) == 0
    assert capsys.readouterr().out.strip() == module.__doc__.strip()
    assert run(entry, BAD_INPUT[path.stem]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
