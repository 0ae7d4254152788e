"""Command line of the terrains: ``python -m wbpose.terrains export out=terrain.obj [key=value ...]``.

    out=<terrain.obj>       the mesh file to write; its extension picks the format
                            (.obj, .stl, .ply, .off or .glb)
    rows=10  cols=20        difficulty levels, and columns (terrain types)
    seed=0                  cell_size=8.0 (m)   horizontal_scale=0.1 (m between height samples)
    border=5.0              width of the flat border (m)
    geometry=heightfield    or primitives: the mesh is then the boxes, slope frustums and
                            height fields the simulation collides with

``export`` builds a ``TerrainGenerator`` from these (defaults: ``TerrainCfg``'s) and writes its
surface mesh.
"""

from __future__ import annotations

import sys

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError
from wbpose.io import check_output_path
from wbpose.terrains.generator import TerrainCfg, TerrainGenerator

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")  # formats trimesh writes
COMMANDS = ("export",)


def export_defaults() -> dict:
    cfg = TerrainCfg()
    return {"out": "", "rows": cfg.num_rows, "cols": cfg.num_cols, "seed": cfg.seed, "cell_size": cfg.cell_size,
            "horizontal_scale": cfg.horizontal_scale, "border": cfg.border, "geometry": cfg.geometry}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        given = f" (got {argv[0]!r})" if argv else ""
        raise ConfigError(f"name a command: python -m wbpose.terrains export out=<mesh file> [key=value ...]{given}")
    args = resolve(parse_overrides(argv[1:]), export_defaults())
    if not args["out"]:
        raise ConfigError("out=<mesh file> is required (.obj, .stl or .ply)")
    check_output_path(args["out"], "out", MESH_SUFFIXES)
    cfg = TerrainCfg(num_rows=args["rows"], num_cols=args["cols"], seed=args["seed"], cell_size=args["cell_size"],
                     horizontal_scale=args["horizontal_scale"], border=args["border"], geometry=args["geometry"])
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
