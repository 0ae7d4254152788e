"""Terrain types and the terrain generator (attached to the simulation through MjSpec).

- ``types``: the terrain types, one pure numpy function per type, and ``TERRAIN_TYPES`` by name.
- ``generator``: ``TerrainCfg`` and ``TerrainGenerator``, a grid of cells (rows: difficulty,
  columns: type) as one height array; ``attach(spec)`` (or calling the generator) adds it to a
  MuJoCo model, ``export_mesh(path)`` writes its collision geometry as a triangle mesh.
  ``TerrainCfg.geometry`` picks the geometry: ``"heightfield"`` (the default) is one MuJoCo
  height field of the whole array; ``"primitives"`` builds the border and the flat, obstacle and
  stairs cells from axis-aligned boxes, each sloped cell from a convex mesh frustum (the slope's
  four planes meet as a minimum, which is one convex solid and no union of boxes) and keeps the
  random rough columns as smaller height fields. ``TerrainCfg.primitive_types`` leaves more types
  in height fields. The height array describes the surface either way; boxes put step edges
  halfway between samples, where the height field ramps from one sample to the next.
- ``primitives``: the greedy cover of a piecewise-constant height array by boxes.
- ``heightmap``: ``HeightMap``, a coarse max-filtered copy queried from torch in batches.

Use::

    from wbpose.robots import get
    from wbpose.sim import build_model
    from wbpose.terrains import TerrainCfg, TerrainGenerator, HeightMap

    terrain = TerrainGenerator(TerrainCfg(num_rows=10, num_cols=20))
    mjm = build_model(get("alma"), terrain=terrain)
    heights = HeightMap(terrain, device="cuda").query(xy)   # xy: (..., 2) tensor on cuda

From the shell, a terrain as a mesh (.obj, .stl or .ply, by extension)::

    python -m wbpose.terrains export out=terrain.obj [rows=N cols=N seed=S]
                                     [cell_size=M horizontal_scale=M border=M]
                                     [geometry=heightfield|primitives]
"""

from wbpose.terrains.generator import (
    CODE_VERSION,
    GEOMETRIES,
    PRIMITIVE_TYPES,
    TerrainCfg,
    TerrainGenerator,
    column_types,
)
from wbpose.terrains.heightmap import HeightMap
from wbpose.terrains.types import (
    TERRAIN_TYPES,
    discrete_obstacles,
    flat,
    pyramid_slope,
    pyramid_slope_frustum,
    pyramid_stairs_down,
    pyramid_stairs_up,
    random_rough,
)

__all__ = [
    "CODE_VERSION", "GEOMETRIES", "PRIMITIVE_TYPES", "TERRAIN_TYPES", "HeightMap", "TerrainCfg", "TerrainGenerator",
    "column_types", "discrete_obstacles", "flat", "pyramid_slope", "pyramid_slope_frustum", "pyramid_stairs_down",
    "pyramid_stairs_up", "random_rough",
]
