"""Exploration sweep patterns (paper Sec. VI, Table III): horizontal, diagonal, spiral.

A pattern is one coverage path over the whole map, a sequence of cells whose square FOV boxes
(``fov`` cells on a side) cover every cell; lanes are ``fov`` cells apart. The path is cut into
one contiguous chunk per scout, and each scout sweeps its chunk in a loop. The paper does not
say how its agents share a sweep; splitting one path is the simplest scheme without overlap.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PATTERNS", "coverage_path", "split_path", "SweepChunk"]

PATTERNS = ("horizontal", "diagonal", "spiral")


def _lanes(n: int, fov: int) -> list[int]:
    half = fov // 2
    lanes = list(range(half, n, fov))
    if not lanes or lanes[-1] + half < n - 1:
        lanes.append(n - 1)
    return lanes


def _horizontal(w: int, h: int, fov: int) -> list[tuple[int, int]]:
    path = []
    for k, y in enumerate(_lanes(h, fov)):
        xs = range(w) if k % 2 == 0 else range(w - 1, -1, -1)
        path += [(x, y) for x in xs]
    return path


def _diagonal(w: int, h: int, fov: int) -> list[tuple[int, int]]:
    """Lanes along x - y = c, c stepped by ``fov``, walked alternately up and down."""
    path = []
    cs = list(range(-(h - 1), w, fov))
    if cs[-1] < w - 1:
        cs.append(w - 1)
    for k, c in enumerate(cs):
        ys = [y for y in range(h) if 0 <= y + c < w]
        if k % 2:
            ys.reverse()
        path += [(y + c, y) for y in ys]
    return path


def _spiral(w: int, h: int, fov: int) -> list[tuple[int, int]]:
    """Square rings from the edge inwards, ring centres ``fov`` cells apart."""
    path, seen = [], set()
    x0, y0, x1, y1 = fov // 2, fov // 2, w - 1 - fov // 2, h - 1 - fov // 2
    while x0 <= x1 and y0 <= y1:
        ring = [(x, y0) for x in range(x0, x1 + 1)] + [(x1, y) for y in range(y0 + 1, y1 + 1)]
        if y1 > y0:
            ring += [(x, y1) for x in range(x1 - 1, x0 - 1, -1)]
        if x1 > x0:
            ring += [(x0, y) for y in range(y1 - 1, y0, -1)]
        for c in ring:
            if c not in seen:
                seen.add(c)
                path.append(c)
        x0, y0, x1, y1 = x0 + fov, y0 + fov, x1 - fov, y1 - fov
    return path


def coverage_path(pattern: str, width_cells: int, height_cells: int, fov_cells: int) -> np.ndarray:
    """``(M, 2)`` int array of ``(ix, iy)`` cells in visiting order."""
    fn = {"horizontal": _horizontal, "diagonal": _diagonal, "spiral": _spiral}.get(pattern)
    if fn is None:
        raise ValueError(f"unknown exploration pattern {pattern!r}; choose from {', '.join(PATTERNS)}")
    return np.asarray(fn(width_cells, height_cells, max(int(fov_cells), 1)), dtype=np.int64)


class SweepChunk:
    """One scout's share of the path, as a loop with cumulative along-path distances."""

    def __init__(self, cells: np.ndarray, cell_size_m: float):
        self.cells = cells
        self.m = len(cells)
        xy = (cells.astype(float) + 0.5) * cell_size_m
        loop = np.vstack([xy, xy, xy[:1]])  # twice round, so a window may wrap once
        self.xy2 = loop[:-1]
        step = np.hypot(*np.diff(loop, axis=0).T)
        self.cum2 = np.concatenate([[0.0], np.cumsum(step)])[: len(self.xy2)]


def split_path(path: np.ndarray, n: int, cell_size_m: float) -> list[SweepChunk]:
    """Cut ``path`` into ``n`` contiguous chunks of (almost) equal length."""
    bounds = np.linspace(0, len(path), n + 1).round().astype(int)
    return [SweepChunk(path[a:b] if b > a else path[a : a + 1], cell_size_m) for a, b in zip(bounds[:-1], bounds[1:])]
