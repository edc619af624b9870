"""CE-TSP pieces (Sec. V-B): Steiner zones of Delta-disks and the order of a tour.

For equal radii, a set of Delta-disks has a common point iff the set's minimum enclosing
circle (MEC) has radius <= Delta; its centre is then a point within Delta of every member,
so one drop point serves the whole zone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Zone", "min_enclosing_circle", "steiner_zones", "tour_order", "path_cost"]

_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class Zone:
    """Indices (into the input points) of the targets served by one point, and its circle."""

    members: tuple[int, ...]
    centre_m: np.ndarray
    radius_m: float


def _circle2(a, b):
    cx, cy = (a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0
    return cx, cy, math.hypot(a[0] - cx, a[1] - cy)


def _circle3(a, b, c):
    ax, ay = a
    bx, by = b[0] - ax, b[1] - ay
    cx, cy = c[0] - ax, c[1] - ay
    d = 2.0 * (bx * cy - by * cx)
    if abs(d) < 1e-12:  # collinear: the widest pair
        return max((_circle2(a, b), _circle2(a, c), _circle2(b, c)), key=lambda t: t[2])
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    ux, uy = (cy * b2 - by * c2) / d, (bx * c2 - cx * b2) / d
    return ax + ux, ay + uy, math.hypot(ux, uy)


def _inside(c, p) -> bool:
    return math.hypot(p[0] - c[0], p[1] - c[1]) <= c[2] * (1.0 + _EPS) + _EPS


def _mec_with(points, p):
    """MEC of ``points + [p]`` given that ``p`` lies on its boundary (Welzl's lemma)."""
    c = (p[0], p[1], 0.0)
    for i, q in enumerate(points):
        if _inside(c, q):
            continue
        c = _circle2(p, q)
        for r in points[:i]:
            if not _inside(c, r):
                c = _circle3(p, q, r)
    return c


def min_enclosing_circle(points) -> tuple[np.ndarray, float]:
    """Minimum enclosing circle ``(centre (2,), radius)`` (incremental Welzl, exact)."""
    pts = [tuple(map(float, p)) for p in np.asarray(points, dtype=float).reshape(-1, 2)]
    if not pts:
        raise ValueError("min_enclosing_circle of no points")
    c = (pts[0][0], pts[0][1], 0.0)
    for i in range(1, len(pts)):
        if not _inside(c, pts[i]):
            c = _mec_with(pts[:i], pts[i])
    return np.array([c[0], c[1]]), float(c[2])


def steiner_zones(points_m, delta_m: float, order=None) -> list[Zone]:
    """Greedy Steiner zones: each zone starts at the first unassigned point of ``order`` and
    takes the unassigned points nearest to that seed first, each one only if the zone's MEC
    stays within ``delta_m``.

    Maximal for this rule: no point of a later zone fits into an earlier one (MEC radius is
    monotone under inclusion, so a point rejected once can never fit later).
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    n = len(pts)
    order = range(n) if order is None else order
    # Only points within 2 Delta of a seed can share its zone: find those pairs in one go
    # (a single point has no one to share with: skip the table).
    if n > 1:
        dist = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
        ii, jj = (dist <= 2.0 * delta_m * (1.0 + _EPS)).nonzero()
        starts = ii.searchsorted(np.arange(n + 1))
    free = [True] * n
    plist = pts.tolist()
    zones: list[Zone] = []
    for s in order:
        s = int(s)
        if not free[s]:
            continue
        free[s] = False
        cand = [int(j) for j in jj[starts[s]:starts[s + 1]] if free[j]] if n > 1 else []
        members = [s]
        c = (plist[s][0], plist[s][1], 0.0)
        if cand:
            member_pts = [tuple(plist[s])]
            drow = dist[s]
            for j in sorted(cand, key=lambda j: drow[j]):
                pj = tuple(plist[j])
                new = c if _inside(c, pj) else _mec_with(member_pts, pj)
                if new[2] <= delta_m * (1.0 + _EPS):
                    c = new
                    members.append(j)
                    member_pts.append(pj)
                    free[j] = False
        zones.append(Zone(tuple(members), np.array([c[0], c[1]]), float(c[2])))
    return zones


def path_cost(start_m, points_m, order) -> float:
    """Length of the open path start -> points[order[0]] -> ... (straight legs)."""
    seq = np.vstack([np.asarray(start_m, dtype=float).reshape(1, 2), np.asarray(points_m, dtype=float)[list(order)]])
    return float(np.hypot(*np.diff(seq, axis=0).T).sum())


def tour_order(start_m, points_m, *, fixed_first: bool = False) -> list[int]:
    """Open-path order from ``start_m``: nearest insertion, then 2-opt until no gain.

    ``fixed_first`` keeps point 0 as the first stop (the fire the scout handed over).
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    n = len(pts)
    if n <= 1:
        return list(range(n))
    allp = np.vstack([np.asarray(start_m, dtype=float).reshape(1, 2), pts])
    dist = np.hypot(*(allp[:, None, :] - allp[None, :, :]).T)
    # Nodes are 1..n in ``dist``; 0 is the start.
    route = [1] if fixed_first else [1 + int(np.argmin(dist[0, 1:]))]
    left = [i for i in range(1, n + 1) if i not in route]
    while left:
        nodes = [0] + route
        j = min(left, key=lambda c: dist[c, nodes].min())
        best, pos = math.inf, len(route)
        lo = 1 if fixed_first else 0
        for k in range(lo, len(route) + 1):
            a = nodes[k]
            added = dist[a, j] + (dist[j, route[k]] - dist[a, route[k]] if k < len(route) else 0.0)
            if added < best - 1e-12:
                best, pos = added, k
        route.insert(pos, j)
        left.remove(j)
    return [r - 1 for r in _two_opt(dist, route, 1 if fixed_first else 0)]


def _two_opt(dist, route, lo: int):
    """2-opt on an open path whose fixed start is node 0 (segment reversal, first gain)."""
    improved = True
    while improved:
        improved = False
        seq = [0] + route
        m = len(seq)
        for i in range(lo, m - 2):
            for j in range(i + 2, m):
                a, b = seq[i], seq[i + 1]
                c = seq[j]
                d_next = seq[j + 1] if j + 1 < m else None
                before = dist[a, b] + (dist[c, d_next] if d_next is not None else 0.0)
                after = dist[a, c] + (dist[b, d_next] if d_next is not None else 0.0)
                if after < before - 1e-9:
                    seq[i + 1:j + 1] = seq[i + 1:j + 1][::-1]
                    improved = True
        route = seq[1:]
    return route
