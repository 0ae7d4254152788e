"""A terrain's height array as collision primitives: boxes where heights are piecewise constant.

MuJoCo's collision surface of a set of solids is their union: at any xy the highest solid's top is
the surface. So a box may stand under any sample it does not rise above, and the boxes of a
piecewise-constant height array are found level by level: for each distinct height ``v``, the
samples at ``v`` are covered by rectangles lying wholly within the samples at ``v`` or higher.
Pyramid stairs up come out as nested squares (one box per step), stairs down as the four sides of
each ring (one ring's side merging with the neighbouring cell's where they meet), and a flat
floor as a few large rectangles. Each box ends halfway between samples, so every sample's square
(``horizontal_scale`` on a side, centred on it) takes the sample's height: a step edge lies
halfway between the two samples on either side of it, where the height field instead ramps
linearly from one to the other.

``cover_levels`` is numpy on the host, once per terrain; it does not run during simulation.
"""

from __future__ import annotations

import numpy as np


def _prefix_sum(mask: np.ndarray) -> np.ndarray:
    p = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    p[1:, 1:] = mask.cumsum(0).cumsum(1)
    return p


class _Rectangles:
    """Rectangle queries on a boolean mask ``allowed``: is [x0, x1] x [y0, y1] (inclusive) all allowed."""

    def __init__(self, allowed: np.ndarray):
        self.p = _prefix_sum(allowed)
        self.nx, self.ny = allowed.shape

    def full(self, x0: int, x1: int, y0: int, y1: int) -> bool:
        p = self.p
        total = p[x1 + 1, y1 + 1] - p[x0, y1 + 1] - p[x1 + 1, y0] + p[x0, y0]
        return total == (x1 - x0 + 1) * (y1 - y0 + 1)

    @staticmethod
    def _reach(ok, start: int, limit: int) -> int:
        """The farthest t from ``start`` towards ``limit`` with ok(t), given ok(start); ok is
        monotone (a rectangle inside the mask stays inside when it shrinks): binary search."""
        step = 1 if limit >= start else -1
        good, bad = start, limit + step
        while abs(bad - good) > 1:
            mid = (good + bad) // 2
            if ok(mid):
                good = mid
            else:
                bad = mid
        return good

    def grow(self, x: int, y: int, rows_first: bool) -> tuple[int, int, int, int]:
        """A maximal allowed rectangle around the sample (x, y): stretched along y then x
        (``rows_first``) or along x then y."""
        full, reach = self.full, self._reach
        if rows_first:
            y0 = reach(lambda t: full(x, x, t, y), y, 0)
            y1 = reach(lambda t: full(x, x, y0, t), y, self.ny - 1)
            x0 = reach(lambda t: full(t, x, y0, y1), x, 0)
            x1 = reach(lambda t: full(x0, t, y0, y1), x, self.nx - 1)
        else:
            x0 = reach(lambda t: full(t, x, y, y), x, 0)
            x1 = reach(lambda t: full(x0, t, y, y), x, self.nx - 1)
            y0 = reach(lambda t: full(x0, x1, t, y), y, 0)
            y1 = reach(lambda t: full(x0, x1, y0, t), y, self.ny - 1)
        return x0, x1, y0, y1


def cover_level(target: np.ndarray, allowed: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles (x0, x1, y0, y1), inclusive sample indices, inside ``allowed`` that together
    cover every True sample of ``target`` (``target`` within ``allowed``).

    Greedy: the first sample left uncovered, in row-major order, seeds a maximal rectangle grown
    both ways (along y first, along x first); the one covering more uncovered samples is kept,
    shrunk to the bounding box of the samples it newly covers, so that no box reaches farther
    than it must (a box's extent is what the broadphase sees).
    """
    remaining = target.copy()
    rects = _Rectangles(allowed)
    out = []
    for x in range(target.shape[0]):
        while True:
            ys = np.flatnonzero(remaining[x])
            if ys.size == 0:
                break
            y = int(ys[0])
            best, best_count = None, -1
            for rows_first in (True, False):
                x0, x1, y0, y1 = rects.grow(x, y, rows_first)
                count = int(remaining[x0:x1 + 1, y0:y1 + 1].sum())
                if count > best_count:
                    best, best_count = (x0, x1, y0, y1), count
            x0, x1, y0, y1 = best
            new = remaining[x0:x1 + 1, y0:y1 + 1]
            hit_x, hit_y = np.flatnonzero(new.any(1)), np.flatnonzero(new.any(0))
            x0, x1 = x0 + int(hit_x[0]), x0 + int(hit_x[-1])
            y0, y1 = y0 + int(hit_y[0]), y0 + int(hit_y[-1])
            remaining[x0:x1 + 1, y0:y1 + 1] = False
            out.append((x0, x1, y0, y1))
    return out


def cover_levels(levels: np.ndarray) -> list[tuple[int, int, int, int, float]]:
    """Boxes (x0, x1, y0, y1, top) whose union's top is ``levels`` at every finite sample.

    ``levels``: (nx, ny) heights; -inf where no box may stand (samples another primitive
    covers). A box of top ``v`` covers samples at ``v`` and may reach over samples higher than
    ``v``, never over lower ones or -inf. Each level is solved in the bounding window of its
    samples: a rectangle reaching outside it would cover none of them.
    """
    flat = levels.ravel()
    idx = np.flatnonzero(np.isfinite(flat))
    order = idx[np.argsort(flat[idx], kind="stable")]
    values = flat[order]
    starts = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
    ny = levels.shape[1]
    boxes = []
    for start, stop in zip(starts, np.r_[starts[1:], len(order)]):
        v = values[start]
        ix, iy = np.divmod(order[start:stop], ny)
        wx0, wx1, wy0, wy1 = ix.min(), ix.max(), iy.min(), iy.max()
        window = levels[wx0:wx1 + 1, wy0:wy1 + 1]
        target = np.zeros(window.shape, dtype=bool)
        target[ix - wx0, iy - wy0] = True
        for x0, x1, y0, y1 in cover_level(target, window >= v):
            boxes.append((int(x0 + wx0), int(x1 + wx0), int(y0 + wy0), int(y1 + wy0), float(v)))
    return boxes
