"""The terrain generator: a grid of terrain cells as one height array, a MuJoCo height field, a mesh.

Layout (legged_gym's curriculum layout): ``num_rows`` rows along x are difficulty levels, from
``difficulty_range[0]`` in row 0 to ``difficulty_range[1]`` in the last row; ``num_cols`` columns
along y are terrain types, given out by the cumulative ``proportions``. A flat border (height 0)
of ``border`` metres surrounds the grid, and the whole is centred at the world origin.

``heights[ix, iy]`` (first axis x) is the height of the sample at
``corner + (ix, iy) * horizontal_scale``; the last row and column of samples close the border, so
the array spans exactly ``num_rows * cell_size + 2 * border`` by ``num_cols * cell_size + 2 * border``.
Between samples the surface is piecewise linear (MuJoCo triangulates its height field the same way).

``TerrainCfg.geometry`` picks how the array becomes collision geometry:

- ``"heightfield"``: one MuJoCo height field of the whole array (geom ``terrain``).
- ``"primitives"``: the cells of ``primitive_types`` and the border as boxes (``terrain_box_<k>``,
  found by ``wbpose.terrains.primitives.cover_levels``), a convex mesh frustum on each sloped cell
  (``terrain_slope_<k>``) over a floor box, and each run of adjacent columns of the other types
  (random rough) as one smaller height field (``terrain_hfield_<k>``). The boxes take each sample's
  height over the sample's square, so step edges lie halfway between samples where the height
  field ramps across; everything else matches the height field at and between the samples.

Either way ``heights`` is the surface: the height map, the cell origins and the settled reset
states read it. All geoms are static geoms of the world body with the ground's collision bits
and friction, so the robot's contact sensors (against the world body) see them as ground.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np

from wbpose.config import FINITE, at_least, bounded, positive
from wbpose.io import atomic_path
from wbpose.sim.model import GROUND_CONTYPE
from wbpose.terrains.primitives import cover_levels
from wbpose.terrains.types import TERRAIN_TYPES, pyramid_slope_frustum

CODE_VERSION = "1"
"""Part of ``TerrainGenerator.key()``: bump it when a change to the code changes what a cfg yields."""

VERTICAL_SCALE = 0.005
"""Passed to the terrain types for the common signature (legged_gym's unit); the heights are floats."""

BASE_THICKNESS = 1.0
"""Depth (m) of the height field's solid base below its lowest point (MuJoCo hfield size[3])."""

SPAWN_PATCH = 1.0
"""Side (m) of the square around a cell centre whose highest point is the cell origin's z."""


GEOMETRIES = ("heightfield", "primitives")
"""The values of ``TerrainCfg.geometry``."""

PRIMITIVE_TYPES = ("flat", "obstacles", "stairs_up", "stairs_down", "slope")
"""Terrain types that ``geometry="primitives"`` can build from boxes (and, for slopes, a convex
mesh). Random rough heights are no union of a few boxes: they stay a height field."""

FRICTION = 1.0
"""Sliding friction of every terrain geom (the ground plane's)."""


FRUSTUM_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7],
                          *[[k, (k + 1) % 4, 4 + (k + 1) % 4] for k in range(4)],
                          *[[k, 4 + (k + 1) % 4, 4 + k] for k in range(4)]])
"""The triangles of a slope frustum (``pyramid_slope_frustum``'s vertices: the bottom square, then
the top one, both counter-clockwise from above), normals outwards: written out, not a convex hull
(which would need scipy)."""


def _default_proportions() -> dict[str, float]:
    return {"flat": 0.1, "rough": 0.2, "obstacles": 0.2, "stairs_up": 0.2, "stairs_down": 0.2, "slope": 0.1}


@dataclasses.dataclass
class TerrainCfg:
    num_rows: int = at_least(1, 10)
    """Difficulty levels (rows along x)."""
    num_cols: int = at_least(1, 20)
    """Columns along y, given out to the terrain types by ``proportions``."""
    cell_size: float = positive(8.0)
    """Side (m) of one square cell; a multiple of ``horizontal_scale``."""
    horizontal_scale: float = positive(0.1)
    """Metres between height samples."""
    border: float = at_least(0, 5.0)
    """Width (m) of the flat border around the grid; a multiple of ``horizontal_scale``."""
    proportions: dict[str, float] = dataclasses.field(default_factory=_default_proportions)
    """Share of the columns per terrain type (names of ``TERRAIN_TYPES``); normalised to sum 1."""
    difficulty_range: tuple[float, float] = bounded((0.0, 1.0), FINITE)
    """Difficulty of the first and of the last row."""
    seed: int = at_least(0, 0)
    """Seeds each cell's generator with its row and column (numpy takes no negative seed)."""
    geometry: str = "heightfield"
    """``"heightfield"`` (the whole array as one MuJoCo height field) or ``"primitives"`` (boxes,
    slope frustums and smaller height fields; see the module docstring)."""
    primitive_types: tuple[str, ...] = PRIMITIVE_TYPES
    """With ``geometry="primitives"``: the types built from primitives; columns of the other
    types stay in height fields. A subset of ``PRIMITIVE_TYPES``."""


def column_types(proportions: dict[str, float], num_cols: int) -> list[str]:
    """The type of each column: column j takes the type whose cumulative share covers (j + 0.5) / num_cols.

    Deterministic, in the order of ``proportions``; a type with a share below half a column may get
    no column.
    """
    unknown = sorted(set(proportions) - set(TERRAIN_TYPES))
    if unknown:
        raise KeyError(f"unknown terrain types {unknown}; known: {', '.join(TERRAIN_TYPES)}")
    names = list(proportions)
    share = np.array([proportions[n] for n in names], dtype=float)
    if (share < 0).any() or share.sum() <= 0:
        raise ValueError(f"terrain proportions must be >= 0 with a positive sum, got {proportions}")
    cumulative = np.cumsum(share / share.sum())
    u = (np.arange(num_cols) + 0.5) / num_cols
    which = np.minimum(np.searchsorted(cumulative, u, side="right"), len(names) - 1)
    return [names[k] for k in which]


def _pixels(length: float, horizontal_scale: float, what: str) -> int:
    px = round(length / horizontal_scale)
    if abs(px * horizontal_scale - length) > 1e-6 * max(1.0, length):
        raise ValueError(f"{what} ({length} m) is not a multiple of horizontal_scale ({horizontal_scale} m)")
    return px


class TerrainGenerator:
    """Builds the height array of a ``TerrainCfg`` on construction (numpy, no MuJoCo needed).

    Usable as the ``terrain`` callback of ``wbpose.sim.build_model``: calling it with an
    ``MjSpec`` attaches the height field (``attach``).

    Attributes:
        heights: (nx, ny) float32 heights (m), first axis x, border included.
        corner: (2,) world xy of sample ``heights[0, 0]``.
        difficulties: (num_rows,) difficulty of each row.
        col_types: type name of each column.
        cell_origins: (num_rows, num_cols, 3) world xy of each cell centre and, as z, the highest
            terrain point within ``SPAWN_PATCH`` (1 m x 1 m) around it: the platform height on
            obstacles, stairs and slopes; above the bumps on rough ground (legged_gym likewise
            spawns on the highest point of the central patch).
    """

    def __init__(self, cfg: TerrainCfg | None = None):
        self.cfg = cfg = cfg if cfg is not None else TerrainCfg()
        if cfg.num_rows < 1 or cfg.num_cols < 1:
            raise ValueError("num_rows and num_cols must be >= 1")
        if cfg.horizontal_scale <= 0:
            raise ValueError("horizontal_scale must be > 0")
        if cfg.geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {', '.join(GEOMETRIES)}, got {cfg.geometry!r}")
        unknown = sorted(set(cfg.primitive_types) - set(PRIMITIVE_TYPES))
        if unknown:
            raise ValueError(f"primitive_types: {unknown} cannot be built from primitives; "
                             f"choose from {', '.join(PRIMITIVE_TYPES)}")
        hs = cfg.horizontal_scale
        self.cell_px = _pixels(cfg.cell_size, hs, "cell_size")
        self.border_px = _pixels(cfg.border, hs, "border")
        if self.cell_px < 2:
            raise ValueError("cell_size must span at least two samples")
        nx = cfg.num_rows * self.cell_px + 2 * self.border_px + 1
        ny = cfg.num_cols * self.cell_px + 2 * self.border_px + 1
        self.corner = -0.5 * (np.array([nx, ny], dtype=float) - 1) * hs

        lo, hi = cfg.difficulty_range
        self.difficulties = lo + (hi - lo) * np.arange(cfg.num_rows) / max(cfg.num_rows - 1, 1)
        self.col_types = column_types(cfg.proportions, cfg.num_cols)

        self.heights = np.zeros((nx, ny), dtype=np.float32)
        for i, difficulty in enumerate(self.difficulties):
            for j, name in enumerate(self.col_types):
                # One generator per cell: a cell does not change when another cell's type does.
                rng = np.random.default_rng([cfg.seed, i, j])
                cell = TERRAIN_TYPES[name](float(difficulty), self.cell_px, hs, VERTICAL_SCALE, rng)
                self.heights[self.cell_slice(i, j)] = cell

        self.cell_origins = self._cell_origins()
        self.primitives = self._primitives() if cfg.geometry == "primitives" else None

    # ------------------------------------------------------------------ geometry
    @property
    def horizontal_scale(self) -> float:
        return self.cfg.horizontal_scale

    @property
    def xs(self) -> np.ndarray:
        """World x of each sample row (first axis of ``heights``)."""
        return self.corner[0] + np.arange(self.heights.shape[0]) * self.horizontal_scale

    @property
    def ys(self) -> np.ndarray:
        """World y of each sample column (second axis of ``heights``)."""
        return self.corner[1] + np.arange(self.heights.shape[1]) * self.horizontal_scale

    @property
    def size(self) -> tuple[float, float]:
        """Extent (m) of the height array along x and y, border included."""
        nx, ny = self.heights.shape
        return (nx - 1) * self.horizontal_scale, (ny - 1) * self.horizontal_scale

    def cell_slice(self, row: int, col: int) -> tuple[slice, slice]:
        """Index of cell (row, col) in ``heights``: ``cell_px`` samples per side, centre at ``cell_px // 2``."""
        x0 = self.border_px + row * self.cell_px
        y0 = self.border_px + col * self.cell_px
        return slice(x0, x0 + self.cell_px), slice(y0, y0 + self.cell_px)

    def _cell_origins(self) -> np.ndarray:
        cfg, hs, c = self.cfg, self.horizontal_scale, self.cell_px // 2
        r = min(round(SPAWN_PATCH / 2 / hs), c)
        origins = np.zeros((cfg.num_rows, cfg.num_cols, 3))
        for i in range(cfg.num_rows):
            for j in range(cfg.num_cols):
                sx, sy = self.cell_slice(i, j)
                ix, iy = sx.start + c, sy.start + c
                origins[i, j, :2] = self.corner + np.array([ix, iy]) * hs
                origins[i, j, 2] = self.heights[ix - r:ix + r + 1, iy - r:iy + r + 1].max()
        return origins

    def key(self) -> str:
        """sha256 of the cfg and ``CODE_VERSION``: equal keys mean equal terrains (for caching)."""
        cfg = dataclasses.asdict(self.cfg)
        if cfg["geometry"] == "heightfield":
            # fields only the primitives read: a height-field terrain's key (and so its cached
            # reset states) does not depend on them
            del cfg["geometry"], cfg["primitive_types"]
        text = json.dumps({"cfg": cfg, "code": CODE_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    # ------------------------------------------------------------------ primitives
    def _primitives(self) -> Primitives:
        """Boxes over the cells of ``primitive_types`` and the border, a frustum per sloped cell,
        a height field per run of the other columns."""
        cfg, hs = self.cfg, self.horizontal_scale
        nx, ny = self.heights.shape
        boxed = [t in cfg.primitive_types for t in self.col_types]
        if any(b and t == "slope" for b, t in zip(boxed, self.col_types)) and self.cell_px % 2:
            # an odd cell has no sample on its far edge, where the frustum meets height 0
            raise ValueError(f"geometry='primitives' with slope cells needs cell_size ({cfg.cell_size} m) to be an "
                             f"even number of samples (horizontal_scale {hs} m)")
        levels = self.heights.copy()
        frustums = []
        for j, name in enumerate(self.col_types):
            for i, difficulty in enumerate(self.difficulties):
                sx, sy = self.cell_slice(i, j)
                if not boxed[j]:
                    levels[sx, sy] = -np.inf  # in a height field: no box may stand there
                elif name == "slope":
                    vertices = pyramid_slope_frustum(float(difficulty), self.cell_px, hs)
                    # the floor under the frustum, at the cell's edge height
                    levels[sx, sy] = self.heights[sx, sy].min()
                    if vertices is not None:
                        frustums.append(vertices + [*self.cell_origins[i, j, :2], 0.0])

        # one height field per run of adjacent non-primitive columns, all rows, with one more
        # sample on every side: its ramps to the neighbours' samples then close the gap up to
        # the boxes, which end halfway between samples
        hfields = []
        j = 0
        while j < cfg.num_cols:
            if boxed[j]:
                j += 1
                continue
            k = j
            while k + 1 < cfg.num_cols and not boxed[k + 1]:
                k += 1
            x0 = self.cell_slice(0, j)[0].start
            x1 = self.cell_slice(cfg.num_rows - 1, j)[0].stop
            y0, y1 = self.cell_slice(0, j)[1].start, self.cell_slice(0, k)[1].stop
            hfields.append((max(x0 - 1, 0), min(x1, nx - 1), max(y0 - 1, 0), min(y1, ny - 1)))
            j = k + 1

        bottom = float(self.heights.min()) - BASE_THICKNESS
        boxes = []
        lo = self.corner
        hi = self.corner + np.array(self.size)
        for x0, x1, y0, y1, top in cover_levels(levels):
            # a box takes its samples' squares, clipped to the array at its outer edge
            a = np.maximum(self.corner + (np.array([x0, y0]) - 0.5) * hs, lo)
            b = np.minimum(self.corner + (np.array([x1, y1]) + 0.5) * hs, hi)
            boxes.append([a[0], b[0], a[1], b[1], bottom, top])
        return Primitives(boxes=np.array(boxes, dtype=float).reshape(-1, 6), frustums=frustums, hfields=hfields)

    def geom_counts(self) -> dict[str, int]:
        """How many geoms ``attach`` adds, by kind."""
        if self.primitives is None:
            return {"hfield": 1}
        p = self.primitives
        return {"box": len(p.boxes), "mesh": len(p.frustums), "hfield": len(p.hfields)}

    # ------------------------------------------------------------------ MuJoCo
    def _add_height_field(self, spec: mujoco.MjSpec, name: str, ix: slice, iy: slice, friction: float) -> None:
        """Samples ``heights[ix, iy]`` as the height field asset and geom ``name``.

        MuJoCo's hfield has ``nrow`` rows along y and ``ncol`` columns along x (row 0 at -y), spans
        ``[-size[0], size[0]] x [-size[1], size[1]]`` around the geom, and rises ``data * size[2]``
        above it, the data normalised to [0, 1]. The compiler renormalises any userdata to
        min 0 / max 1 itself, so the lowest height must be at the geom's z and size[2] must be the
        height range: both are set from the samples here.
        """
        heights = self.heights[ix, iy]
        hs = self.horizontal_scale
        z_lo, z_hi = float(heights.min()), float(heights.max())
        span = z_hi - z_lo if z_hi > z_lo else 1.0  # a flat field: all data 0, any positive scale
        nx, ny = heights.shape
        half_x, half_y = (nx - 1) * hs / 2, (ny - 1) * hs / 2
        x0 = self.corner[0] + (ix.start or 0) * hs
        y0 = self.corner[1] + (iy.start or 0) * hs
        data = ((heights - z_lo) / span).T  # (ny, nx): MuJoCo's row-major rows are along y
        spec.add_hfield(
            name=name,
            size=[half_x, half_y, span, BASE_THICKNESS],
            nrow=ny,
            ncol=nx,
            userdata=np.ascontiguousarray(data, dtype=np.float32).ravel(),
        )
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
                                pos=[x0 + half_x, y0 + half_y, z_lo], **_ground(friction))

    def attach(self, spec: mujoco.MjSpec, name: str = "terrain", friction: float = FRICTION) -> None:
        """Add the terrain's geoms (and assets) to the world body of ``spec``.

        ``heightfield``: the height field asset and geom ``name``. ``primitives``: geoms
        ``<name>_box_<k>``, ``<name>_slope_<k>`` (mesh assets of the same names) and
        ``<name>_hfield_<k>`` (height field assets of the same names).
        """
        if self.primitives is None:
            self._add_height_field(spec, name, slice(None), slice(None), friction)
            return
        p = self.primitives
        for k, (x0, x1, y0, y1, z0, z1) in enumerate(p.boxes):
            spec.worldbody.add_geom(
                name=f"{name}_box_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2],
                size=[(x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2], **_ground(friction))
        for k, vertices in enumerate(p.frustums):
            # MuJoCo takes the convex hull of the vertices as the collision mesh
            spec.add_mesh(name=f"{name}_slope_{k}", uservert=vertices.astype(np.float32).ravel())
            spec.worldbody.add_geom(name=f"{name}_slope_{k}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                    meshname=f"{name}_slope_{k}", **_ground(friction))
        for k, (x0, x1, y0, y1) in enumerate(p.hfields):
            self._add_height_field(spec, f"{name}_hfield_{k}", slice(x0, x1 + 1), slice(y0, y1 + 1), friction)

    def __call__(self, spec: mujoco.MjSpec) -> None:
        self.attach(spec)

    # ------------------------------------------------------------------ mesh
    def _grid_mesh(self, ix: slice, iy: slice):
        """Samples ``heights[ix, iy]`` as a triangle mesh: one vertex per sample, two triangles per square, normals up."""
        import trimesh

        heights = self.heights[ix, iy]
        nx, ny = heights.shape
        gx, gy = np.meshgrid(self.xs[ix], self.ys[iy], indexing="ij")
        vertices = np.stack([gx, gy, heights], axis=-1).reshape(-1, 3)
        v = np.arange(nx * ny).reshape(nx, ny)
        a, b = v[:-1, :-1].ravel(), v[1:, :-1].ravel()  # (ix, iy), (ix + 1, iy)
        c, d = v[1:, 1:].ravel(), v[:-1, 1:].ravel()  # (ix + 1, iy + 1), (ix, iy + 1)
        # Counter-clockwise seen from above, so the normals point up.
        faces = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
        return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)

    def mesh(self):
        """The collision surface as a ``trimesh.Trimesh``.

        ``heightfield``: one vertex per sample, two triangles per square, normals up.
        ``primitives``: the boxes and frustums as closed solids and the height fields' surfaces,
        in one mesh (overlapping, as the geoms overlap; the top faces are the surface).
        """
        import trimesh

        if self.primitives is None:
            return self._grid_mesh(slice(None), slice(None))
        p = self.primitives
        parts = []
        for x0, x1, y0, y1, z0, z1 in p.boxes:
            parts.append(trimesh.creation.box(extents=[x1 - x0, y1 - y0, z1 - z0],
                                              transform=trimesh.transformations.translation_matrix(
                                                  [(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])))
        parts += [trimesh.Trimesh(vertices=v, faces=FRUSTUM_FACES, process=False) for v in p.frustums]
        parts += [self._grid_mesh(slice(x0, x1 + 1), slice(y0, y1 + 1)) for x0, x1, y0, y1 in p.hfields]
        return trimesh.util.concatenate(parts)

    def export_mesh(self, path: str | Path) -> Path:
        """Write the surface mesh; the format follows the extension (.obj, .stl, .ply, ...)."""
        path = Path(path)
        with atomic_path(path) as tmp:  # the temporary file keeps the extension, which picks the format
            self.mesh().export(str(tmp))
        return path


@dataclasses.dataclass
class Primitives:
    """The geoms of ``geometry="primitives"``, in world coordinates.

    boxes: (K, 6) x0, x1, y0, y1, z0, z1 of each axis-aligned box.
    frustums: (8, 3) vertices of each slope cell's convex mesh.
    hfields: (ix0, ix1, iy0, iy1) inclusive sample ranges of ``heights`` kept as height fields.
    """

    boxes: np.ndarray
    frustums: list[np.ndarray]
    hfields: list[tuple[int, int, int, int]]


def _ground(friction: float) -> dict:
    """The geom attributes every terrain geom shares with the ground plane: static collision bit
    ``GROUND_CONTYPE`` (the robot lists it in conaffinity), nothing to collide with each other."""
    return {"contype": GROUND_CONTYPE, "conaffinity": 0, "friction": [friction, 0.005, 0.0001],
            "rgba": [0.45, 0.45, 0.4, 1.0]}
