"""The vectorised Dubins closed forms equal the scalar ones (a second implementation each way), and the
compiled scalar entry points equal their readable forms bit for bit."""

import math

import numpy as np

from planner.dubins import (
    dubins_length,
    dubins_length_py,
    dubins_lengths,
    dubins_to_point,
    dubins_to_point_py,
    dubins_to_points,
)


def test_vectorised_lengths_equal_the_scalar_over_random_poses():
    rng = np.random.default_rng(21)
    n = 3000
    x0, y0, x1, y1 = (rng.uniform(-3000, 3000, n) * rng.choice([0.01, 0.3, 1.0], n) for _ in range(4))
    h0, h1 = rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n)
    r = 600.0
    got = dubins_lengths(x0, y0, h0, x1, y1, h1, r)
    want = np.array([dubins_length((x0[i], y0[i], h0[i]), (x1[i], y1[i], h1[i]), r) for i in range(n)])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-6)


def test_vectorised_to_point_equals_the_scalar_inside_and_outside_the_turn_circles():
    rng = np.random.default_rng(22)
    n = 3000
    r = 500.0
    x, y = rng.uniform(-2000, 2000, n), rng.uniform(-2000, 2000, n)
    h = rng.uniform(0, 2 * math.pi, n)
    reach = rng.choice([0.2, 1.5, 4.0, 10.0], n) * r  # points inside a turn circle, near it and far
    ang = rng.uniform(0, 2 * math.pi, n)
    px, py = x + reach * np.sin(ang), y + reach * np.cos(ang)
    length, head = dubins_to_points(x, y, h, px, py, r)
    for i in range(n):
        want_l, want_h = dubins_to_point((x[i], y[i], h[i]), (px[i], py[i]), r)
        assert math.isclose(length[i], want_l, rel_tol=1e-9, abs_tol=1e-6)
        dh = (head[i] - want_h + math.pi) % (2 * math.pi) - math.pi
        assert abs(dh) < 1e-6 or math.isclose(dubins_length((x[i], y[i], h[i]), (px[i], py[i], head[i]), r), want_l,
                                              rel_tol=1e-9)


def _poses(seed: int, n: int):
    """Random start/goal poses at several scales, with coincident points, equal headings, points on and
    near the turn circles, integer and numpy-scalar coordinates, and headings outside [0, 2 pi)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        r = (150.0, 50.0, 1.0, 600.0)[k % 4]
        scale = (1.0, 50.0, 300.0, 5000.0)[k % 4 if k % 3 else 2]
        p = rng.uniform(-scale, scale, 6)
        p[2], p[5] = rng.uniform(-7.0, 7.0, 2)
        if k % 10 == 0:
            p[3:5] = p[0:2]
        if k % 17 == 0:
            p[5] = p[2]
        if k % 13 == 0:  # a point exactly r or 3r from the left turn centre
            yaw = math.pi / 2.0 - p[2]
            cx, cy = p[0] - r * math.sin(yaw), p[1] + r * math.cos(yaw)
            a = rng.uniform(0, 2 * math.pi)
            m = (1.0, 3.0)[k % 2]
            p[3], p[4] = cx + m * r * math.cos(a), cy + m * r * math.sin(a)
        start = tuple(p[:3]) if k % 7 else tuple(float(v) for v in p[:3])  # numpy scalars or floats
        goal = tuple(p[3:]) if k % 11 else (int(p[3]), int(p[4]), float(p[5]))
        out.append((start, goal, r if k % 19 else int(r)))
    return out


def test_compiled_scalar_length_is_the_readable_one_bit_for_bit():
    for start, goal, r in _poses(31, 20000):
        assert dubins_length(start, goal, r) == dubins_length_py(start, goal, r), (start, goal, r)


def test_compiled_scalar_to_point_is_the_readable_one_bit_for_bit():
    for start, goal, r in _poses(32, 20000):
        assert dubins_to_point(start, goal[:2], r) == dubins_to_point_py(start, goal[:2], r), (start, goal, r)
