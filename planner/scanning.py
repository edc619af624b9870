"""Scanning support (Sec. V-B, Appendix C): the reachable polygon of an action agent.

Eq. 18: ``p_i = p_M + D_i R(+-phi) v/|v|`` with ``phi = omega_max dt / 2``, ``D = v_min dt``
for vertices 1, 2 and ``v_max dt`` for 3, 4; ``(-1)^i`` picks the turn side (i = 1, 3:
clockwise, i.e. to the right). Eq. 18 writes ``D dt`` with ``D = v dt`` (a doubled dt): we read
the displacement as ``v dt``. That is the *arc length* of the hardest turn; the true endpoint
of that arc lies on the same ray at the chord ``2 (v/omega) sin(phi)``: ``exact=True`` gives it.

``first_unreachable`` is the paper's scanning rule as a check on a waypoint list (the planner's
``PlannerConfig.reachable_rule``): every point after the first must lie inside the reachable
polygon of the tanker at the point before it. See docs/PLANNER.md "The reachable-polygon rule".
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["reachable_polygon", "in_polygon", "in_reachable", "first_unreachable", "REACHABLE_RULES"]

#: ``PlannerConfig.reachable_rule`` values: no check (today's planner), dt = the leg's own flight
#: time, dt = a fixed window.
REACHABLE_RULES = ("off", "leg", "step")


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


def in_reachable(position_m, heading_rad: float, point_m, v_min_m_s: float, v_max_m_s: float,
                 omega_max_rad_s: float, dt_s: float) -> bool:
    """Is ``point_m`` inside the paper's (``exact=False``) reachable polygon of a tanker at
    ``position_m`` flying ``heading_rad``, for the window ``dt_s``?

    Eq. 18 is a small-window form: at ``phi = omega dt / 2 >= 90 deg`` its quadrilateral folds
    over and encloses nothing, while a tanker that can turn through 180 degrees within ``dt``
    reaches every bearing; there the test is the displacement annulus
    ``v_min dt <= |point - position| <= v_max dt`` alone."""
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        return False
    if omega_max_rad_s * dt_s / 2.0 >= math.pi / 2.0:
        d = math.hypot(float(point_m[0]) - float(position_m[0]), float(point_m[1]) - float(position_m[1]))
        return v_min_m_s * dt_s <= d <= v_max_m_s * dt_s
    poly = reachable_polygon(position_m, heading_rad, v_min_m_s, v_max_m_s, omega_max_rad_s, dt_s)
    return in_polygon(poly[[0, 2, 3, 1]], point_m)


def first_unreachable(start_m, start_heading_rad: float, points_m, v_min_m_s: float, v_max_m_s: float,
                      omega_max_rad_s: float, speed_m_s: float, rule: str, dt_s: float) -> int | None:
    """Index ``j >= 1`` of the first of ``points_m`` (``(k, 2)``, in flying order from
    ``start_m``) outside the reachable polygon of the tanker at point ``j-1``; ``None`` if all are in.

    The tanker at point ``j-1`` heads along the chord of the leg into it (from point ``j-2``, or
    from ``start_m`` for the first point; ``start_heading_rad`` if that chord has no length).
    The window: ``rule="leg"``: the chord ``j-1 -> j`` over ``speed_m_s`` (that leg's own flight
    time at the planning speed); ``rule="step"``: ``dt_s``; ``rule="off"``: no check."""
    if rule == "off":
        return None
    if rule not in REACHABLE_RULES:
        raise ValueError(f"reachable rule {rule!r} must be one of {REACHABLE_RULES}")
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    prev = np.asarray(start_m, dtype=float).reshape(2)
    for j in range(1, len(pts)):
        a, b = pts[j - 1], pts[j]
        dx, dy = a[0] - prev[0], a[1] - prev[1]
        heading = math.atan2(dx, dy) if dx * dx + dy * dy > 1e-18 else float(start_heading_rad)
        dt = math.hypot(b[0] - a[0], b[1] - a[1]) / speed_m_s if rule == "leg" else float(dt_s)
        if not in_reachable(a, heading, b, v_min_m_s, v_max_m_s, omega_max_rad_s, dt):
            return j
        prev = a
    return None
