"""Terrain types: one square cell of heights per call, as a pure numpy function.

Every type has the signature::

    f(difficulty, size_px, horizontal_scale, vertical_scale, rng) -> np.ndarray (size_px, size_px) float32

``difficulty`` in [0, 1] scales the geometry (ranges below follow legged_gym's curriculum);
sample ``[i, j]`` lies at ``((i - size_px // 2) * horizontal_scale, (j - size_px // 2) * horizontal_scale)``
from the cell centre (first axis x, second y), so the centre of a cell is a sample. Heights are
float metres; ``vertical_scale`` (legged_gym's int16 height unit) is accepted for the common
signature and unused, because MuJoCo height fields store float heights. ``rng`` is the only
source of randomness, so a cell is a function of its arguments.

The cell edge of every type is at or near height 0, the height of the generator's flat border.
``TERRAIN_TYPES`` maps the names used in ``TerrainCfg.proportions`` to the functions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TerrainFn = Callable[[float, int, float, float, np.random.Generator], np.ndarray]

PLATFORM_SIZE = 2.0
"""Side (m) of the flat square left at the centre of obstacles, stairs and slopes: the spawn area."""

ROUGH_GRID = 0.1
"""Spacing (m) of the random heights of ``random_rough``; finer samples interpolate between them."""

STEP_DEPTH = 0.31
"""Tread depth (m) of the pyramid stairs (legged_gym's step_width)."""


def _offsets(size_px: int, horizontal_scale: float) -> np.ndarray:
    """Distance (m) of each sample index from the cell centre along one axis."""
    return (np.arange(size_px) - size_px // 2) * horizontal_scale


def _ring_distance(size_px: int, horizontal_scale: float) -> np.ndarray:
    """Chebyshev distance (m) of each sample from the centre: constant on concentric squares."""
    d = np.abs(_offsets(size_px, horizontal_scale))
    return np.maximum(d[:, None], d[None, :])


def flat(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
         rng: np.random.Generator) -> np.ndarray:
    """Height 0 everywhere, whatever the difficulty."""
    return np.zeros((size_px, size_px), dtype=np.float32)


def random_rough(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Uniform random bumps, peak-to-peak amplitude 0.02 m (difficulty 0) to 0.1 m (difficulty 1).

    Heights are drawn uniformly in [-a/2, a/2], a = 0.02 + 0.08 * difficulty, on a grid of
    ``ROUGH_GRID`` (0.1 m) and interpolated bilinearly onto the samples (no interpolation when the
    samples are that grid). legged_gym uses +-0.05 m on a 0.2 m grid at every level.
    """
    amplitude = 0.02 + 0.08 * difficulty
    pos = np.arange(size_px) * horizontal_scale / ROUGH_GRID  # sample position in coarse cells
    n_coarse = int(np.floor(pos[-1])) + 2
    coarse = rng.uniform(-amplitude / 2, amplitude / 2, size=(n_coarse, n_coarse))
    # Separable linear interpolation: along x, then along y.
    i0 = np.floor(pos).astype(int)
    t = pos - i0
    rows = coarse[i0] * (1 - t)[:, None] + coarse[i0 + 1] * t[:, None]
    heights = rows[:, i0] * (1 - t)[None, :] + rows[:, i0 + 1] * t[None, :]
    return heights.astype(np.float32)


def discrete_obstacles(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
                       rng: np.random.Generator) -> np.ndarray:
    """Random rectangular blocks and pits, 0.05 m (difficulty 0) to 0.25 m (difficulty 1) high.

    With h = 0.05 + 0.2 * difficulty, each block is ``h/2 .. h`` high or deep (random sign), 1 to
    2 m on each side, placed uniformly; a later block covers an earlier one. There are 20 blocks
    per 8 m x 8 m (scaled with the cell area), and the central ``PLATFORM_SIZE`` square (2 m x 2 m)
    is left flat at 0 for spawning. Same ranges as legged_gym's discrete obstacles.
    """
    max_height = 0.05 + 0.2 * difficulty
    cell = size_px * horizontal_scale
    n = max(1, round(20 * (cell / 8.0) ** 2))
    lo_px, hi_px = round(1.0 / horizontal_scale), round(2.0 / horizontal_scale)
    size = rng.integers(lo_px, hi_px + 1, size=(n, 2)).clip(1, size_px)
    start = rng.integers(0, size_px - size + 1)  # per block and axis, so the block fits the cell
    height = rng.uniform(max_height / 2, max_height, size=n) * rng.choice([-1.0, 1.0], size=n)

    idx = np.arange(size_px)
    in_x = (idx >= start[:, :1]) & (idx < start[:, :1] + size[:, :1])  # (n, size_px)
    in_y = (idx >= start[:, 1:]) & (idx < start[:, 1:] + size[:, 1:])
    covered = in_x[:, :, None] & in_y[:, None, :]  # (n, size_px, size_px)
    # The last block covering a sample wins (painter's order), found without a Python loop.
    last = n - 1 - np.argmax(covered[::-1], axis=0)
    heights = np.where(covered.any(axis=0), height[last], 0.0)
    heights[_ring_distance(size_px, horizontal_scale) <= PLATFORM_SIZE / 2 + 1e-9] = 0.0
    return heights.astype(np.float32)


def _pyramid_stairs(difficulty: float, size_px: int, horizontal_scale: float, sign: float) -> np.ndarray:
    step_height = 0.05 + 0.18 * difficulty
    half = size_px * horizontal_scale / 2
    d = np.maximum(_ring_distance(size_px, horizontal_scale), PLATFORM_SIZE / 2)
    # Rings counted from the cell edge inwards: the outermost tread is already one step up (down),
    # every STEP_DEPTH further in one more; the platform takes the level of the ring around it.
    level = np.floor((half - d) / STEP_DEPTH + 1e-9) + 1
    return (sign * step_height * level).astype(np.float32)


def pyramid_stairs_up(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
                      rng: np.random.Generator) -> np.ndarray:
    """Concentric square steps rising to a central platform (the centre is the highest point).

    Step height 0.05 m (difficulty 0) to 0.23 m (difficulty 1), tread depth ``STEP_DEPTH``
    (0.31 m, quantised to the samples: 0.3 or 0.4 m at 0.1 m, 0.31 m on average), the central
    platform at least ``PLATFORM_SIZE`` (2 m) wide. The first step up is at the cell edge.
    """
    return _pyramid_stairs(difficulty, size_px, horizontal_scale, +1.0)


def pyramid_stairs_down(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
                        rng: np.random.Generator) -> np.ndarray:
    """``pyramid_stairs_up`` upside down: steps descending to a central platform (the lowest point)."""
    return _pyramid_stairs(difficulty, size_px, horizontal_scale, -1.0)


def pyramid_slope(difficulty: float, size_px: int, horizontal_scale: float, vertical_scale: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Four planes rising from the cell edge (height 0) to a flat central platform.

    Slope angle 0 (difficulty 0) to 0.4 rad (difficulty 1), i.e. a gradient up to tan(0.4) = 0.42;
    the platform is ``PLATFORM_SIZE`` (2 m) wide. legged_gym's pyramid slope goes to a gradient of 0.4.
    """
    gradient = np.tan(0.4 * difficulty)
    half = size_px * horizontal_scale / 2
    d = np.maximum(_ring_distance(size_px, horizontal_scale), PLATFORM_SIZE / 2)
    return (gradient * (half - d)).astype(np.float32)


def pyramid_slope_frustum(difficulty: float, size_px: int, horizontal_scale: float) -> np.ndarray | None:
    """The solid ``pyramid_slope`` is the top of: (8, 3) vertices, from the cell centre, or None (flat).

    The surface ``gradient * (half - max(|x|, |y|, PLATFORM_SIZE / 2))`` is the minimum of four
    planes and the platform, which is the top of one convex solid: the square frustum between the
    cell's edge at height 0 and the platform at its height (the union of four sloped boxes would
    give their maximum instead). For an even ``size_px`` the samples lie on it, the cell's edge
    (``half`` from the centre) being where the next cell's first sample is.
    """
    gradient = np.tan(0.4 * difficulty)
    half = size_px * horizontal_scale / 2
    p = PLATFORM_SIZE / 2
    top = gradient * (half - p)
    if top <= 0:
        return None
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    return np.concatenate([np.c_[half * corners, np.zeros(4)], np.c_[p * corners, np.full(4, top)]])


TERRAIN_TYPES: dict[str, TerrainFn] = {
    "flat": flat,
    "rough": random_rough,
    "obstacles": discrete_obstacles,
    "stairs_up": pyramid_stairs_up,
    "stairs_down": pyramid_stairs_down,
    "slope": pyramid_slope,
}
