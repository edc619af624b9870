"""Scanning support (Sec. V-B, Appendix C): the reachable polygon of an action agent.

Eq. 18: ``p_i = p_M + D_i R(+-phi) v/|v|`` with ``phi = omega_max dt / 2``, ``D = v_min dt``
for vertices 1, 2 and ``v_max dt`` for 3, 4; ``(-1)^i`` picks the turn side (i = 1, 3:
clockwise, i.e. to the right). Eq. 18 writes ``D dt`` with ``D = v dt`` (a doubled dt): we read
the displacement as ``v dt``. That is the *arc length* of the hardest turn; the true endpoint
of that arc lies on the same ray at the chord ``2 (v/omega) sin(phi)``: ``exact=True`` gives it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["reachable_polygon", "in_polygon"]


def reachable_polygon(position_m, heading_rad: float, v_min_m_s: float, v_max_m_s: float, omega_max_rad_s: float,
                      dt_s: float, *, exact: bool = False) -> np.ndarray:
    """Vertices 1..4 (``(4, 2)`` ENU metres) of the region reachable in ``dt_s``."""
    p = np.asarray(position_m, dtype=float).reshape(2)
    phi = omega_max_rad_s * dt_s / 2.0
    out = np.empty((4, 2))
    for i in range(1, 5):
        v = v_min_m_s if i <= 2 else v_max_m_s
        d = v * dt_s
        if exact and omega_max_rad_s > 0:
            d = 2.0 * (v / omega_max_rad_s) * math.sin(phi)
        h = heading_rad + (-1) ** (i + 1) * phi  # i odd: turn right (+ in compass heading)
        out[i - 1] = p + d * np.array([math.sin(h), math.cos(h)])
    return out


def in_polygon(polygon_m, point_m) -> bool:
    """Point in the (convex or not) polygon, by ray casting; vertices in order 1, 3, 4, 2."""
    poly = np.asarray(polygon_m, dtype=float)
    x, y = float(point_m[0]), float(point_m[1])
    inside = False
    for k in range(len(poly)):
        (x1, y1), (x2, y2) = poly[k], poly[(k + 1) % len(poly)]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
