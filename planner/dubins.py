"""Dubins paths (shortest curvature-bounded paths) for fixed-wing tankers.

No maintained Python library fits (PyPI ``dubins`` is a 2018 Cython build), so the six words
LSL, RSR, LSR, RSL, RLR, LRL are implemented here from Shkel & Lumelsky's normalised
formulas. Public poses are ``(e_m, n_m, heading_rad)`` with the project's compass heading
(from north towards east); internally the maths uses the usual yaw (from east, CCW).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["DubinsPath", "dubins_shortest", "dubins_length", "dubins_to_point", "dubins_length_py",
           "dubins_to_point_py", "sample_path", "WORDS",
           "dubins_lengths", "dubins_to_points", "dubins_length_nb", "dubins_to_point_nb"]

TWO_PI = 2.0 * math.pi
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


def _mod(x: float) -> float:
    return x - TWO_PI * math.floor(x / TWO_PI)


#: Arcs within this many radians of a full turn are a zero arc that rounding pushed below 0
#: (-1e-16 wraps to 2 pi - 1e-16: a whole extra circle). Clamping them costs at most
#: ``1e-9 (R + d)`` metres of end-pose error; a shortest path never holds a full turn.
_ARC_EPS = 1e-9


def _arc(x: float) -> float:
    """An end arc in [0, 2 pi), clamped at 0 (see ``_ARC_EPS``)."""
    a = x - TWO_PI * math.floor(x / TWO_PI)  # _mod inlined: this runs ~10^5 times per plan
    return 0.0 if a >= TWO_PI - _ARC_EPS else a


def _yaw(heading_rad: float) -> float:
    return math.pi / 2.0 - heading_rad


def _heading(yaw: float) -> float:
    return _mod(math.pi / 2.0 - yaw)


@dataclass(frozen=True)
class DubinsPath:
    """A path: start pose, word, segment lengths in metres, radius."""

    start: tuple[float, float, float]
    word: str
    segments_m: tuple[float, float, float]
    radius_m: float

    @property
    def length_m(self) -> float:
        return sum(self.segments_m)


def _words(alpha: float, beta: float, d: float):
    """Normalised (t, p, q) for each feasible word; lengths in units of the radius."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out = {}
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
    p2 = 0.0 if -1e-9 < p2 < 0.0 else p2  # a zero-length straight must not be lost to rounding
    if p2 >= 0:
        th = math.atan2(cb - ca, d + sa - sb)
        out["LSL"] = (_arc(th - alpha), math.sqrt(p2), _arc(beta - th))
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
    p2 = 0.0 if -1e-9 < p2 < 0.0 else p2  # a zero-length straight must not be lost to rounding
    if p2 >= 0:
        th = math.atan2(ca - cb, d - sa + sb)
        out["RSR"] = (_arc(alpha - th), math.sqrt(p2), _arc(th - beta))
    p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
    p2 = 0.0 if -1e-9 < p2 < 0.0 else p2  # a zero-length straight must not be lost to rounding
    if p2 >= 0:
        p = math.sqrt(p2)
        th = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out["LSR"] = (_arc(th - alpha), p, _arc(th - beta))
    p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
    p2 = 0.0 if -1e-9 < p2 < 0.0 else p2  # a zero-length straight must not be lost to rounding
    if p2 >= 0:
        p = math.sqrt(p2)
        th = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out["RSL"] = (_arc(alpha - th), p, _arc(beta - th))
    tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    if abs(tmp) <= 1.0 + 1e-12:
        p = _mod(TWO_PI - math.acos(max(-1.0, min(1.0, tmp))))
        t = _arc(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        out["RLR"] = (t, p, _arc(alpha - beta - t + p))
    tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
    if abs(tmp) <= 1.0 + 1e-12:
        p = _mod(TWO_PI - math.acos(max(-1.0, min(1.0, tmp))))
        t = _arc(-alpha + math.atan2(-ca + cb, d + sa - sb) + p / 2.0)
        out["LRL"] = (t, p, _arc(beta - alpha - t + p))
    return out


def _all_paths(start, goal, radius_m: float):
    x0, y0, h0 = start
    x1, y1, h1 = goal
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / radius_m
    th = math.atan2(dy, dx) if d > 0 else 0.0
    alpha = _mod(_yaw(h0) - th)
    beta = _mod(_yaw(h1) - th)
    return _words(alpha, beta, d)


def dubins_shortest(start, goal, radius_m: float) -> DubinsPath:
    """Shortest Dubins path between two poses ``(e_m, n_m, heading_rad)``."""
    if not radius_m > 0:
        raise ValueError(f"radius_m = {radius_m} must be positive")
    best_w, best_seg, best_len = None, None, math.inf
    for w, seg in _all_paths(start, goal, radius_m).items():
        s = seg[0] + seg[1] + seg[2]
        if s < best_len:
            best_w, best_seg, best_len = w, seg, s
    return DubinsPath(tuple(map(float, start)), best_w, tuple(radius_m * s for s in best_seg), float(radius_m))


def dubins_length_py(start, goal, radius_m: float) -> float:
    """Length in metres of the shortest Dubins path (no path object): the readable form of
    :func:`dubins_length` (same number, bit for bit: ``tests/planner/test_dubins_vectorised.py``)."""
    return radius_m * min(sum(s) for s in _all_paths(start, goal, radius_m).values())


def dubins_to_point_py(start, point, radius_m: float) -> tuple[float, float]:
    """Shortest path to a point with free final heading: ``(length_m, arrival_heading_rad)``; the
    readable form of :func:`dubins_to_point` (same numbers, bit for bit).

    The optimum is a turn then a straight (CS) or two opposite turns (CC) (Bui, Soueres,
    Boissonnat, Laumond 1994); both families are evaluated in closed form.
    """
    x, y, h = start
    px, py = float(point[0]), float(point[1])
    yaw = _yaw(h)
    r = radius_m
    best = (math.inf, h)
    for side in (1.0, -1.0):  # +1 left (CCW), -1 right
        cx, cy = x - side * r * math.sin(yaw), y + side * r * math.cos(yaw)
        psi0 = math.atan2(y - cy, x - cx)
        rq = math.hypot(px - cx, py - cy)
        if rq >= r:  # CS: leave the circle on the tangent through the point
            psi_t = math.atan2(py - cy, px - cx) - side * math.acos(r / rq)
            length = r * _arc(side * (psi_t - psi0)) + math.sqrt(max(rq * rq - r * r, 0.0))
            if length < best[0]:
                best = (length, _heading(psi_t + side * math.pi / 2.0))
        if r <= rq <= 3.0 * r and rq > 0:  # CC: second circle tangent to the first, through the point
            a = (3.0 * r * r + rq * rq) / (2.0 * rq)
            hh = math.sqrt(max(4.0 * r * r - a * a, 0.0))
            ux, uy = (px - cx) / rq, (py - cy) / rq
            for sgn in (1.0, -1.0):
                c2x, c2y = cx + a * ux - sgn * hh * uy, cy + a * uy + sgn * hh * ux
                mx, my = (cx + c2x) / 2.0, (cy + c2y) / 2.0
                arc1 = _arc(side * (math.atan2(my - cy, mx - cx) - psi0))
                psi_p = math.atan2(py - c2y, px - c2x)
                arc2 = _arc(-side * (psi_p - math.atan2(my - c2y, mx - c2x)))
                length = r * (arc1 + arc2)
                if length < best[0]:
                    best = (length, _heading(psi_p - side * math.pi / 2.0))
    if math.isinf(best[0]):  # not reached for r > 0; kept as a safe fallback
        for hf in np.linspace(0.0, TWO_PI, 72, endpoint=False):
            length = dubins_length_py(start, (px, py, float(hf)), r)
            if length < best[0]:
                best = (length, float(hf))
    return best


def _advance(x: float, y: float, yaw: float, kind: str, s: float, r: float):
    if kind == "S":
        return x + s * math.cos(yaw), y + s * math.sin(yaw), yaw
    sign = 1.0 if kind == "L" else -1.0
    phi = s / r
    ny = yaw + sign * phi
    return x + sign * r * (math.sin(ny) - math.sin(yaw)), y - sign * r * (math.cos(ny) - math.cos(yaw)), ny


def sample_path(path: DubinsPath, step_m: float) -> np.ndarray:
    """Poses ``(e_m, n_m, heading_rad)`` every ``step_m`` along the path, end included."""
    x0, y0, h0 = path.start
    total = path.length_m
    n = max(int(math.ceil(total / step_m)), 1)
    out = np.empty((n + 1, 3))
    for i, s in enumerate(np.linspace(0.0, total, n + 1)):
        x, y, yaw = x0, y0, _yaw(h0)
        rest = s
        for kind, seg in zip(path.word, path.segments_m):
            ds = min(rest, seg)
            x, y, yaw = _advance(x, y, yaw, kind, ds, path.radius_m)
            rest -= ds
            if rest <= 0:
                break
        out[i] = (x, y, _heading(yaw))
    return out


# ---------------------------------------------------------------------- vectorised forms
# The same closed forms over arrays (broadcasting every argument), for the policy's
# per-candidate bounds (``policy.durations.first_point_bounds``): one call for all candidate
# fires instead of one Python call each, as compiled loops (numba; ~20 candidates a call, where
# numpy's per-operation overhead dominated: `python -m benchmarks planner`, "vectorised Dubins").
# tests/planner/test_dubins_vectorised.py holds them equal to the scalar functions above.


@numba.njit(cache=True, inline="always")
def _mod_s(x):
    return x - TWO_PI * math.floor(x / TWO_PI)


@numba.njit(cache=True, inline="always")
def _arc_s(x):
    a = x - TWO_PI * math.floor(x / TWO_PI)
    return 0.0 if a >= TWO_PI - _ARC_EPS else a


@numba.njit(cache=True, inline="always")
def _p2_s(x):
    return 0.0 if -1e-9 < x < 0.0 else x


@numba.njit(cache=True)
def dubins_length_nb(x0, y0, h0, x1, y1, h1, r):
    """Compiled scalar :func:`dubins_length` (the six words of :func:`_words`), for kernels elsewhere
    (``policy.durations``); :func:`dubins_lengths` loops over it. (numba's ``math.hypot`` is libm's,
    which differs from Python's in the last bit for ~0.5% of the distances: see :func:`dubins_length`.)"""
    return _length_core(x0, y0, h0, x1, y1, h1, math.hypot(x1 - x0, y1 - y0), r)


@numba.njit(cache=True, inline="always")
def _length_core(x0, y0, h0, x1, y1, h1, dist, r):
    """The six words of :func:`_words` with the start-goal distance ``dist`` given."""
    half_pi = math.pi / 2.0
    dx, dy = x1 - x0, y1 - y0
    d = dist / r
    th = math.atan2(dy, dx) if d > 0 else 0.0
    alpha = _mod_s((half_pi - h0) - th)
    beta = _mod_s((half_pi - h1) - th)
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    best = math.inf
    p2 = _p2_s(2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb))  # LSL
    if p2 >= 0.0:
        t = math.atan2(cb - ca, d + sa - sb)
        s = _arc_s(t - alpha) + math.sqrt(p2) + _arc_s(beta - t)
        best = min(best, s)
    p2 = _p2_s(2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa))  # RSR
    if p2 >= 0.0:
        t = math.atan2(ca - cb, d - sa + sb)
        s = _arc_s(alpha - t) + math.sqrt(p2) + _arc_s(t - beta)
        best = min(best, s)
    p2 = _p2_s(-2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb))  # LSR
    if p2 >= 0.0:
        p = math.sqrt(p2)
        t = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        s = _arc_s(t - alpha) + p + _arc_s(t - beta)
        best = min(best, s)
    p2 = _p2_s(d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb))  # RSL
    if p2 >= 0.0:
        p = math.sqrt(p2)
        t = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        s = _arc_s(alpha - t) + p + _arc_s(beta - t)
        best = min(best, s)
    tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0  # RLR
    if abs(tmp) <= 1.0 + 1e-12:
        p = _mod_s(TWO_PI - math.acos(min(max(tmp, -1.0), 1.0)))
        t = _arc_s(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        s = t + p + _arc_s(alpha - beta - t + p)
        best = min(best, s)
    tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0  # LRL
    if abs(tmp) <= 1.0 + 1e-12:
        p = _mod_s(TWO_PI - math.acos(min(max(tmp, -1.0), 1.0)))
        t = _arc_s(-alpha + math.atan2(-ca + cb, d + sa - sb) + p / 2.0)
        s = t + p + _arc_s(beta - alpha - t + p)
        best = min(best, s)
    return r * best


@numba.njit(cache=True)
def dubins_to_point_nb(x, y, h, px, py, r):
    """Compiled scalar :func:`dubins_to_point` (its CS and CC candidates): ``(length_m, arrival_heading_rad)``,
    for kernels elsewhere (``policy.durations``); :func:`dubins_to_points` loops over it."""
    yaw = math.pi / 2.0 - h
    rs, rc = r * math.sin(yaw), r * math.cos(yaw)
    return _to_point_core(x, y, h, px, py, r, math.hypot(px - (x - rs), py - (y + rc)),
                          math.hypot(px - (x + rs), py - (y - rc)))


@numba.njit(cache=True, inline="always")
def _to_point_core(x, y, h, px, py, r, rq_left, rq_right):
    """The CS and CC candidates of :func:`dubins_to_point`, with the distances from the point to the
    left and the right turn centre given."""
    half_pi = math.pi / 2.0
    yaw = half_pi - h
    b, hd = math.inf, h
    for side in (1.0, -1.0):
        cx, cy = x - side * r * math.sin(yaw), y + side * r * math.cos(yaw)
        psi0 = math.atan2(y - cy, x - cx)
        rq = rq_left if side > 0.0 else rq_right
        if rq >= r:  # CS
            psi_t = math.atan2(py - cy, px - cx) - side * math.acos(r / rq)
            length = r * _arc_s(side * (psi_t - psi0)) + math.sqrt(max(rq * rq - r * r, 0.0))
            if length < b:
                b, hd = length, _mod_s(half_pi - (psi_t + side * half_pi))
        if r <= rq <= 3.0 * r and rq > 0:  # CC
            a = (3.0 * r * r + rq * rq) / (2.0 * rq)
            hh = math.sqrt(max(4.0 * r * r - a * a, 0.0))
            ux, uy = (px - cx) / rq, (py - cy) / rq
            for sgn in (1.0, -1.0):
                c2x, c2y = cx + a * ux - sgn * hh * uy, cy + a * uy + sgn * hh * ux
                mx, my = (cx + c2x) / 2.0, (cy + c2y) / 2.0
                arc1 = _arc_s(side * (math.atan2(my - cy, mx - cx) - psi0))
                psi_p = math.atan2(py - c2y, px - c2x)
                arc2 = _arc_s(-side * (psi_p - math.atan2(my - c2y, mx - c2x)))
                length = r * (arc1 + arc2)
                if length < b:
                    b, hd = length, _mod_s(half_pi - (psi_p - side * half_pi))
    return b, hd


@numba.njit(cache=True)
def _lengths_kernel(x0, y0, h0, x1, y1, h1, r):
    """:func:`dubins_length_nb` per pose pair, in one compiled loop."""
    out = np.empty(x0.size)
    for i in range(x0.size):
        out[i] = dubins_length_nb(x0[i], y0[i], h0[i], x1[i], y1[i], h1[i], r)
    return out


@numba.njit(cache=True)
def _to_points_kernel(x, y, h, px, py, r):
    """:func:`dubins_to_point_nb` per start pose and point, in one compiled loop."""
    n = x.size
    best, head = np.empty(n), np.empty(n)
    for i in range(n):
        best[i], head[i] = dubins_to_point_nb(x[i], y[i], h[i], px[i], py[i], r)
    return best, head


def _flat(*arrays):
    """Broadcast to one shape, flattened float64 for the kernels (which only read them)."""
    arrs = [np.asarray(a, dtype=np.float64) for a in arrays]
    shape = np.broadcast_shapes(*(a.shape for a in arrs))
    flat = []
    for a in arrs:
        if a.shape == shape:
            flat.append(a.ravel())
        elif a.ndim == 0:
            flat.append(np.full(shape, float(a)).ravel())
        else:
            flat.append(np.array(np.broadcast_to(a, shape), dtype=np.float64).ravel())  # an owned copy
    return shape, flat


def dubins_lengths(x0, y0, h0, x1, y1, h1, radius_m: float) -> np.ndarray:
    """:func:`dubins_length` over arrays of start and goal poses (broadcast)."""
    shape, flat = _flat(x0, y0, h0, x1, y1, h1)
    return _lengths_kernel(*flat, float(radius_m)).reshape(shape)


def dubins_to_points(x, y, h, px, py, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dubins_to_point` over arrays of start poses and points (broadcast):
    ``(length_m, arrival_heading_rad)``."""
    shape, flat = _flat(x, y, h, px, py)
    best, head = _to_points_kernel(*flat, float(radius_m))
    return best.reshape(shape), head.reshape(shape)


# ---------------------------------------------------------------------- the scalar entry points
# The planner calls these ~10^5 times per plan: the readable forms above in plain Python cost
# ~10-15 us a call, these ~2-3 us. The distances are Python's ``math.hypot`` (numba's is
# libm's, not always the same last bit); every other operation is the same float64 operation in
# the same order, and sin, cos, atan2, acos are the same libm calls: the results are bit-equal to
# the readable forms (tests/planner/test_dubins_vectorised.py).


def dubins_length(start, goal, radius_m: float) -> float:
    """Length in metres of the shortest Dubins path (no path object)."""
    x0, y0, h0 = float(start[0]), float(start[1]), float(start[2])
    x1, y1, h1 = float(goal[0]), float(goal[1]), float(goal[2])
    return _length_nb_d(x0, y0, h0, x1, y1, h1, math.hypot(x1 - x0, y1 - y0), float(radius_m))


def dubins_to_point(start, point, radius_m: float) -> tuple[float, float]:
    """Shortest path to a point with free final heading: ``(length_m, arrival_heading_rad)``.

    The optimum is a turn then a straight (CS) or two opposite turns (CC) (Bui, Soueres,
    Boissonnat, Laumond 1994); both families are evaluated in closed form.
    """
    x, y, h = float(start[0]), float(start[1]), float(start[2])
    px, py, r = float(point[0]), float(point[1]), float(radius_m)
    yaw = math.pi / 2.0 - h
    rs, rc = r * math.sin(yaw), r * math.cos(yaw)  # the turn centres are (x -+ rs, y +- rc)
    best = _to_point_nb_d(x, y, h, px, py, r, math.hypot(px - (x - rs), py - (y + rc)),
                          math.hypot(px - (x + rs), py - (y - rc)))
    if math.isinf(best[0]):  # not reached for r > 0: the readable form's fallback
        return dubins_to_point_py(start, point, radius_m)
    return best


_length_nb_d = numba.njit(cache=True)(_length_core.py_func)
_to_point_nb_d = numba.njit(cache=True)(_to_point_core.py_func)
