"""A coarse, conservative height map of a terrain, queried from torch in batches.

Built once (numpy) from a ``TerrainGenerator``: on a grid of ``spacing`` metres covering the
height array, each grid point holds the highest height sample within the ``patch`` x ``patch``
square centred on it (a max filter). A query reads the nearest grid point (no interpolation: an
interpolated maximum is no longer an upper bound), so a point gets the highest terrain within
``spacing / 2 + patch / 2`` of it at most and within ``patch / 2 - spacing / 2`` at least.
Points outside the grid read the border height, 0.

``query`` is made of arithmetic, clamp, ``torch.where`` and an integer gather only (no Python
loop over points, no host sync, no boolean-mask indexing), so it can run inside a captured CUDA graph.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from wbpose.terrains.generator import TerrainGenerator

_EPS = 1e-6  # in samples: a sample exactly on the patch edge is inside it


def _range_max(a: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int) -> np.ndarray:
    """``out[k] = a[lo[k]:hi[k] + 1].max(axis)`` along ``axis``, for every k, without a loop over k.

    The windows have few distinct lengths (one or two, fewer at the array's edges): one sliding
    window maximum per length, then a gather of the windows starting at ``lo``.
    """
    a = np.moveaxis(a, axis, 0)
    lengths = hi - lo + 1
    out = np.empty((len(lo),) + a.shape[1:], dtype=a.dtype)
    for length in np.unique(lengths):
        window_max = sliding_window_view(a, int(length), axis=0).max(axis=-1)
        pick = lengths == length
        out[pick] = window_max[lo[pick]]
    return np.moveaxis(out, 0, axis)


class HeightMap:
    """Max-filtered heights on a regular grid, with a batched nearest-grid-point ``query``.

    Attributes:
        values: (gx, gy) float32 tensor of the grid, on ``device``.
        origin: world xy of grid point (0, 0) (the height array's corner).
        spacing: metres between grid points.
    """

    def __init__(self, terrain: TerrainGenerator, spacing: float = 0.1, patch: float = 0.2,
                 device: str | torch.device = "cpu"):
        hs = terrain.horizontal_scale
        if spacing <= 0:
            raise ValueError("spacing must be > 0")
        if patch < hs:
            # Smaller patches could hold no sample at all.
            raise ValueError(f"patch ({patch} m) must be >= the terrain's horizontal_scale ({hs} m)")
        self.spacing = float(spacing)
        self.patch = float(patch)
        self.origin = (float(terrain.corner[0]), float(terrain.corner[1]))

        heights = terrain.heights
        per_axis = []
        for n in heights.shape:
            # Grid points from the corner to the far edge; the patch of each in sample indices.
            count = int(np.floor((n - 1) * hs / spacing + _EPS)) + 1
            centre = np.arange(count) * spacing / hs  # in samples from the corner
            lo = np.ceil(centre - patch / 2 / hs - _EPS).astype(int).clip(0, n - 1)
            hi = np.floor(centre + patch / 2 / hs + _EPS).astype(int).clip(0, n - 1)
            per_axis.append((lo, hi))
        # A max over a rectangle is a max over x of maxima over y: two 1-D passes.
        grid = _range_max(heights, *per_axis[0], axis=0)
        grid = _range_max(grid, *per_axis[1], axis=1)
        self.values = torch.as_tensor(np.ascontiguousarray(grid, dtype=np.float32), device=device)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.values.shape)

    @property
    def device(self) -> torch.device:
        return self.values.device

    def to(self, device: str | torch.device) -> HeightMap:
        """Move the grid to ``device`` (in place); returns self."""
        self.values = self.values.to(device)
        return self

    def query(self, xy: torch.Tensor) -> torch.Tensor:
        """Height at world points ``xy`` (..., 2) -> (...): the nearest grid point's value, 0 outside.

        ``xy`` must be on the map's device (checked on the host, no sync).
        """
        if xy.device != self.values.device:
            raise ValueError(f"query points are on {xy.device}, the height map on {self.values.device}; "
                             "move the map with .to(device) first")
        nx, ny = self.values.shape
        # floor(g + 0.5): round half up (torch.round rounds half to even), same rule on every device
        ix = torch.floor((xy[..., 0] - self.origin[0]) / self.spacing + 0.5).long()
        iy = torch.floor((xy[..., 1] - self.origin[1]) / self.spacing + 0.5).long()
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        flat = ix.clamp(0, nx - 1) * ny + iy.clamp(0, ny - 1)
        h = torch.take(self.values, flat)
        return torch.where(inside, h, 0.0)
