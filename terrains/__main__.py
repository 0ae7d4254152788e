"""Command line of the terrains: ``python -m wbpose.terrains export out=terrain.obj [key=value ...]``.

    out=<terrain.obj>       the mesh file to write; its extension picks the format
                            (.obj, .stl, .ply, .off or .glb)
    rows=10  cols=20        difficulty levels, and columns (terrain types)
    seed=0                  cell_size=8.0 (m)   horizontal_scale=0.1 (m between height samples;
                            at most 100,000,000 samples in all)
    border=5.0              width of the flat border (m)
    geometry=heightfield    or primitives: the mesh is then the boxes, slope frustums and
                            height fields the simulation collides with

``export`` builds a ``TerrainGenerator`` from these (defaults: ``TerrainCfg``'s) and writes its
surface mesh.
"""

from __future__ import annotations

import math
import sys

from wbpose.cli import parse_overrides, resolve
from wbpose.config import field_bound, show
from wbpose.errors import ConfigError
from wbpose.io import check_output_path
from wbpose.terrains.generator import TerrainCfg, TerrainGenerator

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")  # formats trimesh writes
COMMANDS = ("export",)
FIELDS = {"rows": "num_rows", "cols": "num_cols", "seed": "seed", "cell_size": "cell_size",
          "horizontal_scale": "horizontal_scale", "border": "border", "geometry": "geometry"}
"""The export's keys and the ``TerrainCfg`` fields they set."""
MAX_SAMPLES = 100_000_000
"""The most height samples an export builds: 400 MB of heights, and a mesh many times that."""


def export_defaults() -> dict:
    cfg = TerrainCfg()
    return {"out": "", **{key: getattr(cfg, name) for key, name in FIELDS.items()}}


def export_bounds() -> dict:
    """Each number's rule, the ``TerrainCfg`` field's: refused under the key it was given as."""
    return {key: b for key, name in FIELDS.items() if (b := field_bound(TerrainCfg, name)) is not None}


def check_samples(args: dict) -> None:
    """Refuse a terrain of more than ``MAX_SAMPLES`` height samples before its array is allocated:
    a scale far below the default's (a typo in the exponent) asks for terabytes."""
    scale = args["horizontal_scale"]
    nx, ny = (_samples(n * args["cell_size"] + 2 * args["border"], scale) for n in (args["rows"], args["cols"]))
    if nx * ny > MAX_SAMPLES:
        raise ConfigError(f"the terrain would be {_count(nx)} x {_count(ny)} = {nx * ny:.3g} height samples "
                          f"(rows={args['rows']}, cols={args['cols']}, cell_size={show(args['cell_size'])}, "
                          f"border={show(args['border'])}, horizontal_scale={show(scale)}), more than the "
                          f"{MAX_SAMPLES:,} an export builds: a larger horizontal_scale, or fewer or smaller cells")


def _samples(length: float, scale: float) -> float:
    try:
        return length / scale + 1.0
    except OverflowError:  # a count of cells beyond any float
        return math.inf


def _count(x: float) -> str:
    return f"{x:.0f}" if x < 1e12 else f"{x:.3g}"


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        given = f" (got {argv[0]!r})" if argv else ""
        raise ConfigError(f"name a command: python -m wbpose.terrains export out=<mesh file> [key=value ...]{given}")
    args = resolve(parse_overrides(argv[1:]), export_defaults(), export_bounds())
    if not args["out"]:
        raise ConfigError("out=<mesh file> is required (.obj, .stl or .ply)")
    check_samples(args)
    check_output_path(args["out"], "out", MESH_SUFFIXES)
    cfg = TerrainCfg(**{name: args[key] for key, name in FIELDS.items()})
    try:
        terrain = TerrainGenerator(cfg)
        path = terrain.export_mesh(args["out"])
    except ConfigError:
        raise
    except (ValueError, KeyError) as exc:  # sizes the generator refuses
        raise ConfigError(str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)) from None
    nx, ny = terrain.heights.shape
    geoms = ", ".join(f"{n} {kind}" for kind, n in terrain.geom_counts().items())
    print(f"wrote {path}: {nx} x {ny} samples, {terrain.size[0]:g} m x {terrain.size[1]:g} m, "
          f"heights {terrain.heights.min():.2f} .. {terrain.heights.max():.2f} m, {cfg.geometry} ({geoms}), "
          f"key {terrain.key()[:12]}")
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
