"""Dubins paths: known lengths, an independent tangent-line construction, flown samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.dubins import dubins_length, dubins_shortest, dubins_to_point, sample_path

R = 50.0


@pytest.mark.parametrize("goal,length", [
    ((0.0, 300.0, 0.0), 300.0),                                 # straight ahead (north)
    ((2 * R, 0.0, math.pi), math.pi * R),                       # U-turn to the right
    ((R, R, math.pi / 2), math.pi * R / 2),                     # quarter turn right, end heading east
    ((R, R + 120.0, math.pi / 2), math.pi * R / 2 + 120.0),     # straight, then quarter turn
    ((4 * R, 0.0, 0.0), 2 * math.pi * R),                       # S-bend: half right + half left
])
def test_known_lengths(goal, length):
    assert dubins_length((0.0, 0.0, 0.0), goal, R) == pytest.approx(length, abs=1e-9)
    assert dubins_shortest((0.0, 0.0, 0.0), goal, R).length_m == pytest.approx(length, abs=1e-9)


def _csc_tangents(start, goal, r):
    """Independent CSC lengths from circle-tangent geometry (yaw = math angle)."""
    best = math.inf
    y0, y1 = math.pi / 2 - start[2], math.pi / 2 - goal[2]
    for s1 in (1, -1):
        for s2 in (1, -1):
            c1 = np.array(start[:2]) + r * s1 * np.array([-math.sin(y0), math.cos(y0)])
            c2 = np.array(goal[:2]) + r * s2 * np.array([-math.sin(y1), math.cos(y1)])
            dv = c2 - c1
            dist = math.hypot(*dv)
            base = math.atan2(dv[1], dv[0])
            if s1 == s2:
                ell, psi = dist, base
            else:
                if dist < 2 * r:
                    continue
                ell = math.sqrt(dist**2 - 4 * r * r)
                psi = base + s1 * math.atan2(2 * r, ell)
            a1 = (s1 * (psi - y0)) % (2 * math.pi)
            a2 = (s2 * (y1 - psi)) % (2 * math.pi)
            best = min(best, r * (a1 + a2) + ell)
    return best


def test_far_apart_poses_match_the_tangent_construction():
    """For |p1 - p0| >= 4R the optimum is CSC: equals the geometric construction."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        s = (*rng.uniform(-100, 100, 2), rng.uniform(0, 2 * math.pi))
        ang, dist = rng.uniform(0, 2 * math.pi), rng.uniform(4 * R, 12 * R)
        g = (s[0] + dist * math.cos(ang), s[1] + dist * math.sin(ang), rng.uniform(0, 2 * math.pi))
        assert dubins_length(s, g, R) == pytest.approx(_csc_tangents(s, g, R), rel=1e-9, abs=1e-6)


def _fly(start, path, ds=0.05):
    """Euler-integrate a unicycle with the path's word and segment lengths (independent)."""
    x, y, h = start
    for kind, seg in zip(path.word, path.segments_m):
        n = max(int(seg / ds), 1)
        step = seg / n
        k = {"L": -1.0, "R": 1.0, "S": 0.0}[kind] / path.radius_m  # compass heading: right = +
        for _ in range(n):
            hm = h + 0.5 * k * step  # midpoint rule
            x, y, h = x + step * math.sin(hm), y + step * math.cos(hm), h + k * step
    return x, y, h


def test_sampled_paths_are_continuous_respect_the_radius_and_end_at_the_goal():
    rng = np.random.default_rng(1)
    for _ in range(40):
        s = (*rng.uniform(-200, 200, 2), rng.uniform(0, 2 * math.pi))
        g = (*rng.uniform(-200, 200, 2), rng.uniform(0, 2 * math.pi))
        path = dubins_shortest(s, g, R)
        pts = sample_path(path, 2.0)
        steps = np.hypot(*np.diff(pts[:, :2], axis=0).T)
        assert steps.max() <= 2.0 + 1e-9  # continuous: no jumps
        dh = np.abs((np.diff(pts[:, 2]) + math.pi) % (2 * math.pi) - math.pi)
        # Turn radius: a chord c of a circle of radius >= R turns the heading by <= 2 asin(c / 2R).
        assert np.all(dh <= 2 * np.arcsin(np.minimum(steps / (2 * R), 1.0)) + 1e-9)
        assert np.allclose(pts[0], s, atol=1e-9)
        assert math.hypot(pts[-1, 0] - g[0], pts[-1, 1] - g[1]) < 1e-6
        x, y, h = _fly(s, path)
        assert math.hypot(x - g[0], y - g[1]) < 0.05
        assert abs((h - g[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-6
        # The flown polyline is as long as the path (chords of the arcs are barely shorter).
        assert steps.sum() == pytest.approx(path.length_m, rel=1e-3)


def test_free_heading_path_is_the_best_over_final_headings():
    rng = np.random.default_rng(2)
    for _ in range(60):
        s = (0.0, 0.0, rng.uniform(0, 2 * math.pi))
        p = rng.uniform(-6 * R, 6 * R, 2)
        length, heading = dubins_to_point(s, p, R)
        grid = min(dubins_length(s, (p[0], p[1], h), R) for h in np.linspace(0, 2 * math.pi, 720, endpoint=False))
        assert length <= grid + 1e-6
        assert length >= grid - R * 2 * math.pi / 720 * 2 - 1e-6
        assert dubins_length(s, (p[0], p[1], heading), R) == pytest.approx(length, rel=1e-6, abs=1e-6)


def test_bad_radius_raises():
    with pytest.raises(ValueError):
        dubins_shortest((0, 0, 0), (1, 1, 0), 0.0)


def _right(h):
    return np.array([math.cos(h), -math.sin(h)])  # unit vector to the right of compass heading h


def _turn(pose, side, angle, r):
    """Fly an arc of ``angle`` rad (side +1 right, -1 left) by rotating about the turn centre."""
    p, h = np.array(pose[:2]), pose[2]
    centre = p + side * r * _right(h)
    h1 = h + side * angle
    return (*(centre - side * r * _right(h1)), h1 % (2 * math.pi))


def _straight(pose, d):
    return (pose[0] + d * math.sin(pose[2]), pose[1] + d * math.cos(pose[2]), pose[2])


@pytest.mark.parametrize("shape", ["turn-straight", "straight-turn", "straight"])
def test_a_zero_end_arc_is_not_a_full_circle(shape):
    """A path whose first or last arc is exactly 0 (rounding can make it -1e-16, which wrapped to
    2 pi: one extra circle in ~1 of 100 such cases): the shortest path is at most the flown one."""
    rng = np.random.default_rng(3)
    for _ in range(1500):
        r = rng.uniform(10.0, 700.0)
        s = (*rng.uniform(-1000, 1000, 2), rng.uniform(0, 2 * math.pi))
        side, angle, d = rng.choice([1, -1]), rng.uniform(0.01, 3.0), rng.uniform(0.0, 2000.0)
        if shape == "turn-straight":
            g, flown = _straight(_turn(s, side, angle, r), d), r * angle + d
        elif shape == "straight-turn":
            g, flown = _turn(_straight(s, d), side, angle, r), r * angle + d
        else:
            g, flown = _straight(s, d), d
        assert dubins_length(s, g, r) <= flown + 1e-6 * (r + d)
        path = dubins_shortest(s, g, r)
        assert all(seg >= 0.0 for seg in path.segments_m)
        assert all(seg < 2 * math.pi * r for w, seg in zip(path.word, path.segments_m) if w != "S")
        assert math.hypot(*(sample_path(path, 50.0)[-1, :2] - g[:2])) < 1e-5 * (r + d)
        if shape == "turn-straight":  # the free-heading path to the point is at most as long
            assert dubins_to_point(s, g[:2], r)[0] <= flown + 1e-6 * (r + d)
