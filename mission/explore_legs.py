"""Explore legs: each scout's share of the scenario's sweep pattern, flown one straight run at a time.

The pattern and its split among scouts are ``policy.coverage``'s (the same the learning environment
uses); this module only cuts a scout's chunk into legs a GUIDED goto can fly: from the scout's
cursor, the longest straight run of cells (at most ``max_leg_cells``), and a transit leg first
when the scout is away from its cursor (after an exploit). A scout that finishes its chunk starts
it again; :meth:`SweepPlan.all_covered_since` says whether every chunk was flown whole after a time.
When the team changes (a scout lost or back), :meth:`SweepPlan.resplit` splits the same pattern
among the scouts there are now: a lost scout's cells are in the others' new chunks. Each scout
starts its new chunk at the cell nearest to it; that first, partial lap does not count as a
whole loop, so the team believes the map covered only once every new chunk was flown whole.
"""

from __future__ import annotations

import math

import numpy as np

from policy.coverage import coverage_path, split_path

__all__ = ["SweepPlan"]


class SweepPlan:
    def __init__(self, chunks, cell_size_m: float, max_leg_cells: int = 20):
        self.chunks = chunks
        self.cell_m = cell_size_m
        self.max_leg = max_leg_cells
        self.cursor = [0] * len(chunks)
        self.loop_start_t = [0.0] * len(chunks)
        self.loops: list[list[tuple[float, float]]] = [[] for _ in chunks]

    @classmethod
    def from_scenario(cls, sc, n_scouts: int, max_leg_cells: int = 20) -> SweepPlan:
        path = coverage_path(sc.mission.exploration_pattern, sc.map.width_cells, sc.map.height_cells,
                             sc.scouts.fov_cells)
        return cls(split_path(path, max(n_scouts, 1), sc.map.cell_size_m), sc.map.cell_size_m, max_leg_cells)

    def resplit(self, sc, poses_en, t_s: float = 0.0) -> SweepPlan:
        """The scenario's pattern split among ``len(poses_en)`` scouts at these positions (a
        new plan; each cursor at its chunk's nearest cell, see the module docstring)."""
        new = SweepPlan.from_scenario(sc, len(poses_en), self.max_leg)
        for k, (e, n) in enumerate(poses_en):
            xy = (new.chunks[k].cells.astype(float) + 0.5) * new.cell_m
            d = np.hypot(xy[:, 0] - e, xy[:, 1] - n) if math.isfinite(e) and math.isfinite(n) else np.zeros(len(xy))
            new.cursor[k] = int(np.argmin(d))
            new.loop_start_t[k] = t_s if new.cursor[k] == 0 else -math.inf  # a partial lap is no loop
        return new

    def _xy(self, k: int, i: int) -> np.ndarray:
        c = self.chunks[k].cells[i % self.chunks[k].m]
        return (c.astype(float) + 0.5) * self.cell_m

    def resume_point(self, k: int) -> tuple[float, float]:
        """Where scout ``k``'s sweep continues (its cursor's cell centre, ENU m)."""
        e, n = self._xy(k, self.cursor[k])
        return float(e), float(n)

    def progress(self, k: int) -> float:
        return self.cursor[k] / max(self.chunks[k].m, 1)

    def next_leg(self, k: int, from_en, t_s: float = 0.0) -> tuple[float, float]:
        """The end of scout ``k``'s next leg (and advance its cursor past it)."""
        ch = self.chunks[k]
        i = self.cursor[k]
        start = self._xy(k, i)
        if math.hypot(*(start - np.asarray(from_en, float))) > 1.5 * self.cell_m:
            return float(start[0]), float(start[1])  # transit to the cursor first
        j = i
        step = None
        while j + 1 < ch.m and j - i < self.max_leg:
            d = ch.cells[j + 1] - ch.cells[j]
            if step is None:
                step = d
            elif not np.array_equal(d, step) or np.abs(d).max() > 1:
                break
            j += 1
        if j + 1 >= ch.m:  # chunk done: next leg starts a new loop
            self.loops[k].append((self.loop_start_t[k], t_s))
            self.loop_start_t[k] = t_s
            self.cursor[k] = 0
        else:
            self.cursor[k] = j
        end = self._xy(k, j)
        return float(end[0]), float(end[1])

    def all_covered_since(self, t_s: float) -> bool:
        return all(any(a >= t_s for a, _ in loops) for loops in self.loops)
