"""Terrains built from primitives (``TerrainCfg.geometry="primitives"``) on the CPU: the box cover,
rays cast on the compiled models of both geometries against the height array and the height map,
the geoms' collision bits, the geom count of the default grid, the contact sensors on boxes, the
mesh export, and the pose_tracking env standing on the stairs."""

import mujoco
import numpy as np
import pytest
import torch
import trimesh

from wbpose.sim import build_model
from wbpose.sim.model import GROUND_CONTYPE, home_state
from wbpose.terrains import PRIMITIVE_TYPES, HeightMap, TerrainCfg, TerrainGenerator
from wbpose.terrains.__main__ import main as terrains_cli
from wbpose.terrains.primitives import cover_levels

TOL = 1e-3  # m: the float32 heights and MuJoCo's ray arithmetic


def small_cfg(**kw):
    kw = {"num_rows": 3, "num_cols": 6, "cell_size": 4.0, "border": 2.0, "seed": 3, **kw}
    return TerrainCfg(**kw)


@pytest.fixture(scope="module")
def robot():
    from wbpose.robots import get

    return get("alma")


@pytest.fixture(scope="module", params=["heightfield", "primitives"])
def model(request, robot):
    gen = TerrainGenerator(small_cfg(geometry=request.param))
    return gen, build_model(robot, terrain=gen)


@pytest.fixture(scope="module")
def prims(robot):
    gen = TerrainGenerator(small_cfg(geometry="primitives"))
    return gen, build_model(robot, terrain=gen)


def cast_down(mjm, xy, top=10.0):
    """Heights and geom ids where vertical rays from ``top`` at ``xy`` (n, 2) first hit a static geom."""
    mjd = mujoco.MjData(mjm)
    mjd.qpos[2] = 100.0  # the robot out of the way of the rays
    mujoco.mj_forward(mjm, mjd)
    z, ids = np.empty(len(xy)), np.empty(len(xy), dtype=int)
    geom = np.zeros(1, np.int32)
    down = np.array([0.0, 0.0, -1.0])
    for k, (x, y) in enumerate(xy):
        z[k] = top - mujoco.mj_ray(mjm, mjd, np.array([x, y, top]), down, None, 1, -1, geom)
        ids[k] = geom[0]
    return z, ids


def corner_samples(gen, xy):
    """The four samples around each point (n, 4) and its nearest sample's height (n,)."""
    f = (xy - gen.corner) / gen.horizontal_scale
    top = np.array(gen.heights.shape) - 1
    i = np.clip(np.floor(f).astype(int), 0, top - 1)
    h = gen.heights
    corners = np.stack([h[i[:, 0], i[:, 1]], h[i[:, 0] + 1, i[:, 1]], h[i[:, 0], i[:, 1] + 1],
                        h[i[:, 0] + 1, i[:, 1] + 1]], axis=1)
    n = np.clip(np.floor(f + 0.5).astype(int), 0, top)
    return corners, h[n[:, 0], n[:, 1]], f


def cell_type_at(gen, xy):
    """The terrain type under each point ('border' outside the grid)."""
    f = np.floor((xy - gen.corner) / gen.horizontal_scale + 0.5).astype(int) - gen.border_px
    row, col = f[:, 0] // gen.cell_px, f[:, 1] // gen.cell_px
    inside = (f >= 0).all(1) & (row < gen.cfg.num_rows) & (col < gen.cfg.num_cols)
    return np.array([gen.col_types[c] if ok else "border" for c, ok in zip(col, inside)])


# ---------------------------------------------------------------------- the box cover
def union_top(boxes, shape):
    top = np.full(shape, -np.inf)
    for x0, x1, y0, y1, v in boxes:
        top[x0:x1 + 1, y0:y1 + 1] = np.maximum(top[x0:x1 + 1, y0:y1 + 1], v)
    return top


@pytest.mark.parametrize("seed", range(5))
def test_the_union_of_the_boxes_is_the_levels(seed):
    rng = np.random.default_rng(seed)
    blocks = rng.integers(-2, 3, size=(7, 9)).astype(np.float32)
    blocks[rng.random(blocks.shape) < 0.1] = -np.inf  # blocks no box may reach
    levels = blocks.repeat(4, 0).repeat(3, 1)
    boxes = cover_levels(levels)
    top = union_top(boxes, levels.shape)
    np.testing.assert_array_equal(top, levels)
    assert len(boxes) <= np.isfinite(blocks).sum()  # at most one box per block, not one per sample


def test_stairs_up_are_nested_boxes_and_stairs_down_rings_of_four():
    gen = TerrainGenerator(small_cfg(geometry="primitives", num_rows=1, num_cols=1, border=0.0,
                                     proportions={"stairs_up": 1.0}, difficulty_range=(0.5, 0.5)))
    # without a border, the samples closing the array at its far edges (height 0) remain: an L
    # that one box under the whole stairs covers (the stairs are higher), or two (stairs down)
    levels = len(np.unique(gen.heights[gen.cell_slice(0, 0)]))
    assert gen.geom_counts() == {"box": levels + 1, "mesh": 0, "hfield": 0}  # one box per step
    gen = TerrainGenerator(small_cfg(geometry="primitives", num_rows=1, num_cols=1, border=0.0,
                                     proportions={"stairs_down": 1.0}, difficulty_range=(0.5, 0.5)))
    levels = len(np.unique(gen.heights[gen.cell_slice(0, 0)]))
    assert gen.geom_counts()["box"] == 4 * (levels - 1) + 1 + 2  # four sides per ring, one platform


# ---------------------------------------------------------------------- rays on the compiled model
def test_rays_hit_the_height_array(model):
    """Everywhere, the surface lies between the four samples around the point (both geometries);
    where those are equal it is their height. Boxes take the nearest sample's height away from
    the lines halfway between samples, where their edges are."""
    gen, mjm = model
    rng = np.random.default_rng(1)
    lo, hi = gen.corner, gen.corner + np.array(gen.size)
    xy = rng.uniform(lo + 1e-3, hi - 1e-3, size=(4000, 2))
    # and points on each cell's inner treads and edges
    xy = np.concatenate([xy, gen.cell_origins[..., :2].reshape(-1, 2)
                         + rng.uniform(-1.9, 1.9, size=(gen.cell_origins[..., 0].size, 2))])
    z, ids = cast_down(mjm, xy)
    assert (ids >= 0).all() and all(mjm.geom_bodyid[i] == 0 for i in np.unique(ids))
    corners, nearest, f = corner_samples(gen, xy)
    assert (z >= corners.min(1) - TOL).all() and (z <= corners.max(1) + TOL).all()
    level = np.ptp(corners, axis=1) == 0
    np.testing.assert_allclose(z[level], corners[level, 0], atol=TOL)
    assert level.mean() > 0.3
    if gen.cfg.geometry == "primitives":
        # all four samples around the point in boxed cells (next to a height field or a slope,
        # the neighbour's ramp may reach over a box's half square)
        hs = gen.horizontal_scale
        boxed = np.ones(len(xy), dtype=bool)
        for dx in (0.0, hs):
            for dy in (0.0, hs):
                kinds = cell_type_at(gen, (np.floor(f) + 0.5) * hs + gen.corner + [dx - hs / 2, dy - hs / 2])
                boxed &= np.isin(kinds, ["flat", "obstacles", "stairs_up", "stairs_down", "border"])
        away = (np.abs(f - np.floor(f) - 0.5) > 1e-3).all(1)  # not on a box edge
        pick = boxed & away
        np.testing.assert_allclose(z[pick], nearest[pick], atol=TOL)
        steps = pick & (np.ptp(corners, axis=1) > 0.01)
        assert steps.sum() > 50  # the points did cross step edges
    # the height map is an upper bound of the surface: what the target check reads
    hmap = HeightMap(gen).query(torch.as_tensor(xy, dtype=torch.float32)).numpy()
    assert (hmap >= z - TOL).all()


def test_the_two_geometries_agree_at_the_samples(prims, robot):
    gen, mjm = prims
    hf = build_model(robot, terrain=TerrainGenerator(small_cfg()))
    rng = np.random.default_rng(2)
    ix = rng.integers(1, gen.heights.shape[0] - 1, 600)
    iy = rng.integers(1, gen.heights.shape[1] - 1, 600)
    xy = np.stack([gen.xs[ix], gen.ys[iy]], 1)
    z_prims, _ = cast_down(mjm, xy)
    z_hf, _ = cast_down(hf, xy)
    np.testing.assert_allclose(z_prims, gen.heights[ix, iy], atol=TOL)
    np.testing.assert_allclose(z_hf, gen.heights[ix, iy], atol=TOL)


# ---------------------------------------------------------------------- geoms
def test_every_terrain_geom_is_ground(prims, robot):
    gen, mjm = prims
    static = [i for i in range(mjm.ngeom) if mjm.geom_bodyid[i] == 0]
    counts = gen.geom_counts()
    assert len(static) == sum(counts.values())
    kinds = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
             int(mujoco.mjtGeom.mjGEOM_HFIELD): "hfield"}
    assert {k: sum(kinds[int(mjm.geom_type[i])] == k for i in static) for k in counts} == counts
    assert counts["mesh"] == 2 and counts["hfield"] == 1  # two slope cells above difficulty 0, one rough column
    for i in static:
        assert mjm.geom(i).name.startswith("terrain_")
        assert mjm.geom_contype[i] == GROUND_CONTYPE and mjm.geom_conaffinity[i] == 0
        assert mjm.geom_friction[i, 0] == pytest.approx(1.0)
    assert mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_GEOM, "ground") < 0


def test_the_default_grid_geom_count():
    gen = TerrainGenerator(TerrainCfg(geometry="primitives"))
    counts = gen.geom_counts()
    # 10 x 20 cells: 18 sloped cells (row 0 is flat), the 4 rough columns as one height field
    assert counts["mesh"] == 18 and counts["hfield"] == 1
    assert counts["box"] <= 2800
    # stairs up: at most one box per step and cell (ring 1 is shared along a row)
    per_cell = [len(np.unique(gen.heights[gen.cell_slice(i, j)]))
                for i in range(10) for j, t in enumerate(gen.col_types) if t == "stairs_up"]
    boxes = gen.primitives.boxes
    x, y = (boxes[:, 0] + boxes[:, 1]) / 2, (boxes[:, 2] + boxes[:, 3]) / 2
    kinds = cell_type_at(gen, np.stack([x, y], 1))
    assert (kinds == "stairs_up").sum() <= sum(per_cell)
    # obstacles left in the height field: the stairs, flat cells and border alone
    fewer = TerrainGenerator(TerrainCfg(geometry="primitives",
                                        primitive_types=("flat", "stairs_up", "stairs_down", "slope")))
    assert fewer.geom_counts()["box"] <= 1100 and fewer.geom_counts()["hfield"] == 1


def test_cfg_checks_and_keys():
    with pytest.raises(ValueError, match="geometry"):
        TerrainGenerator(small_cfg(geometry="boxes"))
    with pytest.raises(ValueError, match="primitive_types"):
        TerrainGenerator(small_cfg(geometry="primitives", primitive_types=("rough",)))
    with pytest.raises(ValueError, match="even"):
        TerrainGenerator(small_cfg(geometry="primitives", cell_size=4.1))
    assert set(PRIMITIVE_TYPES) == {"flat", "obstacles", "stairs_up", "stairs_down", "slope"}
    # a height-field terrain keeps the key it had before the geometry fields (its cached reset
    # states stay valid); the primitives get their own
    hf = TerrainGenerator(small_cfg())
    assert hf.key() == "5c116342ebb44cf4b43e41e9e78fcf88b6306ee95435ce6a6edb54cedf4eda0a"
    p = TerrainGenerator(small_cfg(geometry="primitives"))
    assert p.key() != hf.key()
    np.testing.assert_array_equal(p.heights, hf.heights)
    np.testing.assert_array_equal(p.cell_origins, hf.cell_origins)


def test_contact_sensors_see_the_boxes(prims, robot):
    """A robot dropped on the stairs platform of every row: its feet's contact sensors (against
    the world body) report the box they stand on."""
    gen, mjm = prims
    mjd = mujoco.MjData(mjm)
    qpos, _, ctrl = home_state(mjm, robot)
    col = gen.col_types.index("stairs_up")
    feet = [mjm.geom(g).id for g in robot.foot_geoms]
    adr = [mjm.sensor_adr[mjm.sensor(f"contact_feet_{g}").id] for g in robot.foot_geoms]
    for row in range(gen.cfg.num_rows):
        mujoco.mj_resetData(mjm, mjd)
        mjd.qpos[:] = qpos
        mjd.qpos[:3] = gen.cell_origins[row, col] + [0.0, 0.0, robot.spawn_height + 0.05]
        mjd.ctrl[:] = ctrl
        for _ in range(400):  # 2 s
            mujoco.mj_step(mjm, mjd)
        base = mjd.qpos[2] - gen.cell_origins[row, col, 2]
        assert base > 0.3, (row, base)
        assert all(mjd.sensordata[a] > 0 for a in adr), row
        touched = {c.geom2 if c.geom1 in feet else c.geom1 for c in mjd.contact[:mjd.ncon]
                   if c.geom1 in feet or c.geom2 in feet}
        assert touched and all(mjm.geom(g).name.startswith("terrain_box_") for g in touched)


# ---------------------------------------------------------------------- mesh export
def test_the_exported_mesh_is_the_collision_geometry(prims, tmp_path):
    gen, mjm = prims
    path = gen.export_mesh(tmp_path / "terrain.ply")
    mesh = trimesh.load(path, force="mesh", process=False)
    lo = [gen.corner[0], gen.corner[1], gen.primitives.boxes[:, 4].min()]
    hi = [gen.corner[0] + gen.size[0], gen.corner[1] + gen.size[1], gen.heights.max()]
    np.testing.assert_allclose(mesh.bounds, [lo, hi], atol=1e-4)
    # rays on the mesh hit where they hit the MuJoCo geoms
    rng = np.random.default_rng(3)
    xy = rng.uniform(gen.corner + 0.05, gen.corner + np.array(gen.size) - 0.05, size=(200, 2))
    f = (xy - gen.corner) / gen.horizontal_scale
    xy = xy[(np.abs(f - np.floor(f) - 0.5) > 0.02).all(1)]  # off the box edges (shared faces)
    z, _ = cast_down(mjm, xy)
    np.testing.assert_allclose(highest_face(mesh, xy), z, atol=TOL)


def highest_face(mesh, xy):
    """Where a vertical ray from above at each point first meets the mesh: the highest triangle
    whose xy projection holds the point (walls, whose projection is a line, left out)."""
    tri = mesh.triangles  # (F, 3, 3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    keep = np.abs(area) > 1e-9
    a, b, c, area = a[keep], b[keep], c[keep], area[keep]
    p = xy[:, None, :]  # (N, 1, 2)
    u = ((b[:, 0] - p[..., 0]) * (c[:, 1] - p[..., 1]) - (c[:, 0] - p[..., 0]) * (b[:, 1] - p[..., 1])) / area
    v = ((c[:, 0] - p[..., 0]) * (a[:, 1] - p[..., 1]) - (a[:, 0] - p[..., 0]) * (c[:, 1] - p[..., 1])) / area
    w = 1.0 - u - v
    inside = (u >= -1e-9) & (v >= -1e-9) & (w >= -1e-9)
    z = u * a[:, 2] + v * b[:, 2] + w * c[:, 2]
    return np.where(inside, z, -np.inf).max(axis=1)


def test_cli_exports_the_primitives(tmp_path, capsys):
    out = tmp_path / "t.obj"
    assert terrains_cli(["export", f"out={out}", "rows=2", "cols=6", "cell_size=4", "border=1",
                         "geometry=primitives"]) == 0
    text = capsys.readouterr().out
    assert "primitives (" in text and " box" in text and "1 hfield" in text
    mesh = trimesh.load(out, force="mesh", process=False)
    np.testing.assert_allclose(mesh.bounds[:, :2], [[-5.0, -13.0], [5.0, 13.0]], atol=1e-4)


# ---------------------------------------------------------------------- the env on primitives
@pytest.fixture(scope="module")
def prims_env(tmp_path_factory):
    from wbpose import tasks
    from wbpose.config import apply_overrides
    from wbpose.envs import ManagerBasedRLEnv

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WBPOSE_CACHE", str(tmp_path_factory.mktemp("cache")))
        cfg = tasks.get("pose_tracking").env_cfg()
        # the override a command line passes (train.py, python -m wbpose.bench)
        apply_overrides({"env": cfg}, {"env.scene.terrain.geometry": "primitives", "env.scene.num_envs": 12,
                                       "env.device": "cpu", "env.scene.terrain.num_rows": 2,
                                       "env.scene.terrain.num_cols": 6, "env.scene.terrain.cell_size": 4.0,
                                       "env.events.reset_robot.params.per_cell": 3})
        yield ManagerBasedRLEnv(cfg)


def test_the_env_stands_on_the_primitive_stairs(prims_env):
    env = prims_env
    assert env.terrain.cfg.geometry == "primitives"
    mjm = env.sim.mjm
    assert sum(mjm.geom_bodyid == 0) == sum(env.terrain.geom_counts().values())
    stairs = torch.tensor([t.startswith("stairs") for t in env.terrain_col_types])
    # every row of both stairs types
    env.terrain_levels.copy_(torch.arange(12) // 6 % 2)
    env.reset(torch.arange(12))
    on_stairs = stairs[env.terrain_types]
    assert on_stairs.sum() == 4
    assert ((env.sim.qpos[:, :2] - env.env_origins[:, :2]).abs() < 2.0).all()  # on the chosen cells
    up = env.terrain_col_types.index("stairs_up")
    assert env.env_origins[6 + up, 2] > env.env_origins[up, 2] > 0  # the stairs' platforms, both rows
    for _ in range(10):
        obs, rew, dones, extras = env.step(torch.zeros(12, env.num_actions))
        assert torch.isfinite(rew).all()
    assert int(env.unstable_count) == 0
    ground = env.height_map.query(env.sim.qpos[:, :2])
    assert (env.sim.qpos[:, 2] - ground > 0.3).all()  # standing, not fallen through the boxes
    # the feet's contact sensors (terminations and rewards read them) register the boxes
    feet = env.state.foot_forces_w[on_stairs]
    assert (feet.norm(dim=-1) > 1.0).all(), feet
    assert not dones[on_stairs].any()
