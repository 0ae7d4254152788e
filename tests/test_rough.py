"""pose_tracking on the rough mix, on a small terrain grid: settled reset states, terrain-aware
targets, curriculum placement, and training end to end."""

import json

import pytest
import torch
from conftest import run_script

from wbpose.envs.initial_states import tilt_deg

SMALL = {"num_rows": 2, "num_cols": 6, "cell_size": 4.0}


@pytest.fixture(scope="module")
def rough_env(tmp_path_factory):
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    # this module's own dataset cache, also for the train.py and play.py it starts; the tests
    # after it see the environment as it was
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WBPOSE_CACHE", str(tmp_path_factory.mktemp("cache")))
        cfg = tasks.get("pose_tracking").env_cfg()
        cfg.scene.num_envs = 12
        cfg.device = "cpu"
        for key, value in SMALL.items():
            setattr(cfg.scene.terrain, key, value)
        cfg.events["reset_robot"].params["per_cell"] = 3
        yield ManagerBasedRLEnv(cfg)


@pytest.mark.slow
def test_the_small_grid_holds_every_terrain_type(rough_env):
    assert sorted(rough_env.terrain_col_types) == sorted(["flat", "rough", "obstacles", "stairs_up", "stairs_down",
                                                          "slope"])


def test_settled_states_are_stable_on_every_terrain_type(rough_env):
    states = rough_env.event_manager.terms["reset_robot"]._instance.states
    assert (states.count > 0).all(), states.count  # every cell kept some state
    for r in range(states.rows):
        for c in range(states.cols):
            q = states.qpos[r, c, : int(states.count[r, c])]
            assert (tilt_deg(q[:, 3:7]) < 55.0).all()
            ground = rough_env.height_map.query(q[:, :2])
            assert (q[:, 2] - ground > 0.3).all()  # standing on the surface, not inside it


def test_settled_states_are_cached_per_contact_options(rough_env, tmp_path, monkeypatch):
    """Another env.sim.cone / impratio settles again (the states depend on the contacts); the
    same ones load what was cached."""
    import numpy as np

    from wbpose.envs import initial_states as ist

    monkeypatch.setenv("WBPOSE_CACHE", str(tmp_path))
    settled = []

    def settle(robot, terrain, mjm, **params):  # the cache's keying alone, without the physics
        settled.append(params)
        rows, cols = terrain.cell_origins.shape[:2]
        return {"qpos": np.zeros((rows, cols, 1, mjm.nq), np.float32), "valid": np.ones((rows, cols, 1), bool)}

    monkeypatch.setattr(ist, "settle", settle)
    env = rough_env
    for solver in (None, {}, {"impratio": 1.0}, {"impratio": 1.0}, {"cone": "elliptic"}, None):
        ist.load_or_settle(env.robot, env.terrain, env.sim.mjm, per_cell=1, solver=solver)
    assert len(settled) == 3  # the MJCF's options, impratio 1, the elliptic cone
    assert len(list((tmp_path / "initial_states").glob("*.npz"))) == 3


def test_worlds_start_on_their_own_cell(rough_env):
    origins = rough_env.env_origins
    xy = rough_env.sim.qpos[:, :2]
    cell = rough_env.terrain.cfg.cell_size
    assert ((xy - origins[:, :2]).abs() < cell / 2).all()
    # q_init of the leg reward is the settled pose of the reset, not q_def
    torch.testing.assert_close(rough_env.reset_joint_pos, rough_env.sim.qpos[:, 7:25])


def test_targets_respect_the_terrain_margin(rough_env):
    from wbpose.utils.math import quat_apply, yaw_quat

    cmd = rough_env.command("ee_pose")
    heading = yaw_quat(rough_env.reset_base_quat_w)
    fallback = rough_env.reset_base_pos_w + quat_apply(heading, cmd.fallback_pos_b.expand(12, 3))
    checked = 0
    for _ in range(5):
        before = int(cmd.fallbacks)
        cmd.resample(torch.ones(12, dtype=torch.bool))
        ground = rough_env.height_map.query(cmd.target_pos_w[:, :2])
        ok = cmd.target_pos_w[:, 2] >= ground + 0.08 - 1e-5
        is_fallback = (cmd.target_pos_w - fallback).norm(dim=-1) < 1e-5
        assert int(cmd.fallbacks) - before == int(is_fallback.sum())  # every fallback counted, no other
        assert ok[~is_fallback].all()  # the kernel's ground lookup is the height map's
        checked += int((~is_fallback).sum())
    assert checked > 30


def test_stepping_the_rough_env_is_stable(rough_env):
    for _ in range(10):
        obs, rew, dones, extras = rough_env.step(torch.zeros(12, 18))
        assert torch.isfinite(rew).all()
    assert int(rough_env.unstable_count) == 0


@pytest.mark.slow
def test_pose_tracking_trains_on_the_rough_mix_and_resumes_its_curriculum(rough_env, tmp_path):
    args = ["task=pose_tracking", "num_envs=12", "device=cpu", "log_root=logs",
            *(f"env.scene.terrain.{k}={v}" for k, v in SMALL.items()), "env.events.reset_robot.params.per_cell=3"]
    # rough_env set WBPOSE_CACHE: the same grid and reset params load its settled states
    for extra in (["max_iterations=1"], ["max_iterations=2", "resume=true"]):
        run_script("train.py", *args, *extra, cwd=tmp_path)
    run = next((tmp_path / "logs" / "pose_tracking").iterdir())
    first = torch.load(run / "model_0.pt", weights_only=False)["infos"]["env_state"]["curriculum"]
    second = torch.load(run / "model_1.pt", weights_only=False)["infos"]["env_state"]["curriculum"]
    assert first["terrain_levels"]["levels"].shape == (12,)
    # 24 steps complete no command, so no level moves: the resumed run kept the saved levels
    # (fresh ones would be redrawn at random)
    assert torch.equal(first["terrain_levels"]["levels"], second["terrain_levels"]["levels"])
    run_script("play.py", "task=pose_tracking", "num_envs=6", "device=cpu", "log_root=logs", "terrain=stairs_up",
               "level=1", "max_steps=20", cwd=tmp_path)
    report = json.loads((run / "play_report.json").read_text())
    assert report["num_envs"] == 6
    out = run_script("play.py", "task=pose_tracking", "device=cpu", "log_root=logs", "terrain=lava", cwd=tmp_path,
                     check=False)
    assert out.returncode == 2 and "available" in out.stderr


def test_the_resampling_kernels_ground_lookup_is_the_height_maps(rough_env):
    import warp as wp
    from wbpose.tasks.pose_tracking.mdp import kernels

    @wp.kernel
    def lookup(hmap: wp.array2d(dtype=wp.float32), origin: wp.vec2, spacing: float,
               xy: wp.array2d(dtype=wp.float32), out: wp.array(dtype=wp.float32)):
        i = wp.tid()
        out[i] = kernels.ground_height(hmap, 1, origin, spacing, xy[i, 0], xy[i, 1])

    hm = rough_env.height_map
    gx, gy = hm.shape
    lo = torch.tensor(hm.origin) - 1.0  # a margin outside the grid, where both read 0
    span = torch.tensor([gx * hm.spacing, gy * hm.spacing]) + 2.0
    xy = lo + span * torch.rand(4000, 2)
    out = torch.zeros(4000)
    wp.launch(lookup, dim=4000, device="cpu", inputs=[wp.from_torch(hm.values), wp.vec2(*hm.origin), hm.spacing,
                                                      wp.from_torch(xy), wp.from_torch(out)])
    expect = hm.query(xy)
    assert (expect != 0).float().mean() > 0.1  # the points hit the terrain, not only flat cells and the border
    torch.testing.assert_close(out, expect)
