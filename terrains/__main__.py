"""Command line of the terrains: ``python -m wbpose.terrains export --out terrain.obj [options]``.

``export`` builds a ``TerrainGenerator`` from the options (defaults: ``TerrainCfg``'s) and writes
its surface mesh; the extension of ``--out`` picks the format (.obj, .stl, .ply).
"""

from __future__ import annotations

import argparse
import sys

from wbpose.cli import CliError
from wbpose.config import check_output_path
from wbpose.terrains.generator import TerrainCfg, TerrainGenerator

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")  # formats trimesh writes


def main(argv: list[str] | None = None) -> int:
    defaults = TerrainCfg()
    parser = argparse.ArgumentParser(prog="python -m wbpose.terrains", description="Terrain tools.")
    commands = parser.add_subparsers(dest="command", required=True)
    export = commands.add_parser("export", help="write the terrain as a triangle mesh")
    export.add_argument("--out", required=True, help="mesh file; .obj, .stl or .ply")
    export.add_argument("--rows", type=int, default=defaults.num_rows, help="difficulty levels")
    export.add_argument("--cols", type=int, default=defaults.num_cols, help="columns (terrain types)")
    export.add_argument("--seed", type=int, default=defaults.seed)
    export.add_argument("--cell-size", type=float, default=defaults.cell_size, help="cell side (m)")
    export.add_argument("--horizontal-scale", type=float, default=defaults.horizontal_scale,
                        help="metres between height samples")
    export.add_argument("--border", type=float, default=defaults.border, help="flat border width (m)")
    args = parser.parse_args(argv)

    cfg = TerrainCfg(num_rows=args.rows, num_cols=args.cols, seed=args.seed, cell_size=args.cell_size,
                     horizontal_scale=args.horizontal_scale, border=args.border)
    try:
        check_output_path(args.out, "--out", MESH_SUFFIXES)
        terrain = TerrainGenerator(cfg)
        path = terrain.export_mesh(args.out)
    except (ValueError, KeyError, CliError) as exc:
        parser.error(str(exc))
    nx, ny = terrain.heights.shape
    print(f"wrote {path}: {nx} x {ny} samples, {terrain.size[0]:g} m x {terrain.size[1]:g} m, "
          f"heights {terrain.heights.min():.2f} .. {terrain.heights.max():.2f} m, key {terrain.key()[:12]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
