"""Reachable polygon (Eq. 18, 49) against a unicycle flown from first principles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.scanning import in_polygon, reachable_polygon


def _fly(p, heading, v, omega, dt, n=20_000):
    """Integrate a unicycle at constant speed and turn rate (compass heading, + = right)."""
    x, y, h = float(p[0]), float(p[1]), heading
    step = dt / n
    for _ in range(n):
        hm = h + 0.5 * omega * step
        x, y, h = x + v * step * math.sin(hm), y + v * step * math.cos(hm), h + omega * step
    return np.array([x, y])


@pytest.mark.parametrize("heading,dt", [(0.3, 4.0), (2.0, 10.0), (5.5, 1.0)])
def test_exact_vertices_are_the_hardest_turn_endpoints(heading, dt):
    p, vmin, vmax, om = np.array([120.0, -40.0]), 45.0, 80.0, 0.12
    poly = reachable_polygon(p, heading, vmin, vmax, om, dt, exact=True)
    want = [_fly(p, heading, vmin, om, dt), _fly(p, heading, vmin, -om, dt),
            _fly(p, heading, vmax, om, dt), _fly(p, heading, vmax, -om, dt)]
    assert np.allclose(poly, want, atol=1e-3)


def test_paper_vertices_lie_on_the_same_rays_at_the_arc_length():
    p, heading, vmin, vmax, om, dt = np.array([0.0, 0.0]), 1.0, 50.0, 80.0, 0.1, 6.0
    paper = reachable_polygon(p, heading, vmin, vmax, om, dt)
    exact = reachable_polygon(p, heading, vmin, vmax, om, dt, exact=True)
    phi = om * dt / 2
    for k, v in enumerate([vmin, vmin, vmax, vmax]):
        assert math.hypot(*(paper[k] - p)) == pytest.approx(v * dt)
        # Eq. 18 rotates the unit velocity by +-phi = omega dt / 2: same direction as the arc chord.
        u, w = paper[k] - p, exact[k] - p
        assert abs(math.atan2(u[0] * w[1] - u[1] * w[0], u @ w)) < 1e-12
        assert math.hypot(*w) == pytest.approx(v * dt * math.sin(phi) / phi)
    # Vertex 1 / 3 are the right turns (compass heading + phi).
    assert math.atan2(*(paper[0] - p)) == pytest.approx(heading + phi)
    # For small dt the paper's polygon converges to the exact one.
    small = reachable_polygon(p, heading, vmin, vmax, om, 0.1)
    small_exact = reachable_polygon(p, heading, vmin, vmax, om, 0.1, exact=True)
    assert np.max(np.hypot(*(small - small_exact).T)) < 1e-3


def test_straight_flight_lands_inside_the_polygon():
    p, heading = np.array([0.0, 0.0]), 0.7
    poly = reachable_polygon(p, heading, 50.0, 80.0, 0.1, 5.0)
    ring = poly[[0, 2, 3, 1]]  # 1 -> 3 -> 4 -> 2 goes round the polygon
    assert in_polygon(ring, _fly(p, heading, 65.0, 0.0, 5.0, n=100))
    assert not in_polygon(ring, _fly(p, heading, 30.0, 0.0, 5.0, n=100))  # slower than v_min
