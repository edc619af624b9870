"""Steiner zones and tour order against brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.zones import min_enclosing_circle, path_cost, steiner_zones, tour_order


def _mec_brute(pts):
    """Smallest circle through 2 or 3 of the points that contains them all."""
    best = (None, math.inf)
    cands = []
    for a, b in itertools.combinations(pts, 2):
        cands.append(((a + b) / 2, math.hypot(*(a - b)) / 2))
    for a, b, c in itertools.combinations(pts, 3):
        m = np.array([[b[0] - a[0], b[1] - a[1]], [c[0] - a[0], c[1] - a[1]]]) * 2
        if abs(np.linalg.det(m)) < 1e-9:
            continue
        rhs = np.array([b @ b - a @ a, c @ c - a @ a])
        o = np.linalg.solve(m, rhs)
        cands.append((o, math.hypot(*(o - a))))
    for o, r in cands:
        if r < best[1] and np.all(np.hypot(*(pts - o).T) <= r + 1e-7):
            best = (o, r)
    return best


def test_mec_matches_brute_force():
    rng = np.random.default_rng(0)
    for n in (2, 3, 4, 6, 9):
        for _ in range(30):
            pts = rng.normal(0, 30, (n, 2))
            c, r = min_enclosing_circle(pts)
            _, rb = _mec_brute(pts)
            assert r == pytest.approx(rb, rel=1e-7, abs=1e-9)
            assert np.all(np.hypot(*(pts - c).T) <= r + 1e-7)
    assert min_enclosing_circle([[1.0, 2.0]])[1] == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_zones_cover_within_delta_and_are_maximal(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 400, (6, 2))
    pts = np.vstack([c + rng.normal(0, 15, (5, 2)) for c in centres])
    delta = 20.0
    order = rng.permutation(len(pts))
    zones = steiner_zones(pts, delta, order)
    members = sorted(i for z in zones for i in z.members)
    assert members == list(range(len(pts)))  # a partition
    for k, z in enumerate(zones):
        assert np.all(np.hypot(*(pts[list(z.members)] - z.centre_m).T) <= delta + 1e-9)
        _, r = _mec_brute(pts[list(z.members)]) if len(z.members) > 1 else (None, 0.0)
        assert r <= delta + 1e-9
        # Maximal for the greedy rule: nothing that was still free could have joined.
        for later in zones[k + 1:]:
            for j in later.members:
                assert min_enclosing_circle(pts[list(z.members) + [j]])[1] > delta
    assert zones[0].members[0] == order[0]  # the seed order is respected
    assert len(steiner_zones(pts, 0.0)) == len(pts)
    assert len(steiner_zones(pts, 1e6)) == 1


def test_tour_order_close_to_brute_force_and_two_opt_optimal():
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(40):
        n = int(rng.integers(2, 8))
        pts = rng.uniform(0, 1000, (n, 2))
        start = rng.uniform(-500, 0, 2)
        order = tour_order(start, pts)
        assert sorted(order) == list(range(n))
        best = min(path_cost(start, pts, p) for p in itertools.permutations(range(n)))
        ratios.append(path_cost(start, pts, order) / best)
        # No improving 2-opt move is left (checked by trying them all).
        c0 = path_cost(start, pts, order)
        for i in range(0, n):
            for j in range(i + 1, n):
                alt = order[:i] + order[i:j + 1][::-1] + order[j + 1:]
                assert path_cost(start, pts, alt) >= c0 - 1e-6
    assert max(ratios) < 1.25 and np.mean(ratios) < 1.05


def test_tour_order_fixed_first():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 1000, (6, 2))
    order = tour_order((2000.0, 2000.0), pts, fixed_first=True)
    assert order[0] == 0 and sorted(order) == list(range(6))
