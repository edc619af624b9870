"""Service-time upper bounds T_UB (paper Sec. V-D, Appendix B), as pure functions.

All functions return ``None`` for "no finite bound" and otherwise a finite time >= 0; they
never return NaN or a negative time (non-finite or out-of-range values give ``None``). Malformed
calls raise ``ValueError`` naming the argument: an unknown ``case``, an ``alpha`` outside
(0, 1) or NaN, ``n < 1``, lists of mismatched lengths.

Model of a tanker serving an ordered list (the same model the Monte Carlo tests fly):
leg ``k`` starts where target ``k-1`` was served; the tanker first spends the leg's turning
overhead ``o_k / v`` (Dubins length minus the straight chord, computed on the planned
geometry), then flies straight at speed ``v`` to intercept target ``k``. With every target's
true speed below its quantile ``zeta_k`` (probability ``>= 1 - alpha`` each, independent),
the chained bound below holds for the whole list, hence with probability ``>= (1-alpha)^n``
(Eq. 22 read the right way round, see PAPER_NOTES).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "intercept_time",
    "intercept_bound",
    "case1_bounds",
    "case2_bounds",
    "expected_arrivals",
    "spread_root",
    "case3_bound",
    "escape_time",
    "clamp_to_battery",
    "guarantee_probability",
    "service_time_bound",
]


def _finite(*xs) -> bool:
    return all(map(math.isfinite, xs))


def _time(x: float | None) -> float | None:
    """A time or "no bound": never NaN, inf or negative."""
    return x if x is not None and math.isfinite(x) and x >= 0.0 else None


def intercept_time(d_m, qdot_m_s, v_m_s: float) -> float | None:
    """Exact intercept (Eq. 27, corrected): smallest ``tau > 0`` with ``|d + qdot tau| = v tau``.

    ``d = q - p`` is target minus pursuer. ``None`` when the target cannot be caught.
    """
    dx, dy = float(d_m[0]), float(d_m[1])
    ux, uy = float(qdot_m_s[0]), float(qdot_m_s[1])
    v = float(v_m_s)
    if not _finite(dx, dy, ux, uy, v) or v < 0:
        return None
    dd = dx * dx + dy * dy
    if dd == 0.0:
        return 0.0
    du = dx * ux + dy * uy
    a = v * v - (ux * ux + uy * uy)  # (v^2 - |qdot|^2) tau^2 - 2 d.qdot tau - |d|^2 = 0
    if abs(a) < 1e-12 * max(v * v, 1e-300):
        return _time(dd / (-2.0 * du)) if du < 0 else None
    disc = du * du + a * dd
    if disc < 0:
        return None
    s = math.sqrt(disc)
    if a > 0:
        return _time((du + s) / a)  # the only positive root
    # Target faster than the pursuer: both roots share a sign; the earlier one is the catch.
    roots = [r for r in ((du + s) / a, (du - s) / a) if r > 0]
    return _time(min(roots)) if roots else None


def intercept_bound(dist_m: float, zeta_m_s: float, v_m_s: float) -> float | None:
    """Conservative intercept with the alpha-quantile speed: ``tau <= |d| / (v - zeta)``."""
    if not _finite(dist_m, zeta_m_s, v_m_s) or dist_m < 0 or zeta_m_s < 0 or v_m_s <= zeta_m_s:
        return None
    return _time(dist_m / (v_m_s - zeta_m_s))


def case1_bounds(path_lengths_m, v_m_s: float, t0_s: float = 0.0) -> np.ndarray | None:
    """Eq. 23 per point: ``t0 +`` cumulative flown length / v (stationary targets)."""
    lengths = np.asarray(path_lengths_m, dtype=float)
    if not (math.isfinite(v_m_s) and v_m_s > 0) or not np.all(np.isfinite(lengths)) or np.any(lengths < 0):
        return None
    return t0_s + np.cumsum(lengths) / v_m_s


def _same_length(**lists) -> int:
    """The common length of the named lists; ``ValueError`` naming them when they differ."""
    lens = {name: len(x) for name, x in lists.items()}
    if len(set(lens.values())) > 1:
        raise ValueError("mismatched lengths: " + ", ".join(f"{k} has {v}" for k, v in lens.items()))
    return next(iter(lens.values()))


def case2_bounds(chords_m, overheads_m, zetas_m_s, v_m_s: float, t0_s: float = 0.0) -> np.ndarray | None:
    """Eq. 24-25 with chained conservative intercepts; per-point arrival bounds.

    ``chords_m[k]`` = distance between the current mean positions of point k-1 and k (point
    -1 = the tanker, which does not move), ``overheads_m[k]`` = turning overhead of leg k,
    ``zetas_m_s[k]`` = speed quantile of point k. The distance to close on leg k is at most
    ``chord_k + zeta_k (B_{k-1} + o_k/v) + zeta_{k-1} B_{k-1}`` (both ends have drifted).
    ``t0_s``: the tanker waits there until then (fires drift meanwhile). Every step is
    monotone in ``B_{k-1}``, so chaining the bounds bounds the chain.
    """
    n = _same_length(chords_m=chords_m, overheads_m=overheads_m, zetas_m_s=zetas_m_s)
    if not (math.isfinite(v_m_s) and v_m_s > 0 and math.isfinite(t0_s) and t0_s >= 0):
        return None
    b = float(t0_s)
    z_prev = 0.0
    out = np.empty(n)
    for k, (c, o, z) in enumerate(zip(chords_m, overheads_m, zetas_m_s)):
        if not (c >= 0 and o >= 0 and z >= 0 and _finite(c, o, z)):
            return None
        start = b + o / v_m_s
        leg = intercept_bound(c + z * start + z_prev * b, z, v_m_s)
        if leg is None:
            return None
        b = start + leg
        z_prev = z
        out[k] = b
    return out if np.all(np.isfinite(out)) else None


def expected_arrivals(start_m, centres_m, velocities_m_s, overheads_m, v_m_s: float,
                      t0_s: float = 0.0) -> np.ndarray | None:
    """Mean-velocity chain of exact intercepts (where to aim); ``(n,)`` times or ``None``."""
    n = _same_length(centres_m=centres_m, velocities_m_s=velocities_m_s, overheads_m=overheads_m)
    p = np.asarray(start_m, dtype=float)
    t = float(t0_s)
    out = np.empty(n)
    for k in range(n):
        t += overheads_m[k] / v_m_s
        q = centres_m[k] + velocities_m_s[k] * t
        tau = intercept_time(q - p, velocities_m_s[k], v_m_s)
        if tau is None:
            return None
        t += tau
        p = centres_m[k] + velocities_m_s[k] * t
        out[k] = t
    return out


def spread_root(t2_s: float, a: float, b: float) -> float | None:
    """Smallest positive root of ``z - a z (b z + 1) = T2`` (Eq. 46-48, corrected).

    ``a b z^2 - (1 - a) z + T2 = 0``; the paper's ``beta = 1 + a`` and ``-beta`` are sign
    slips (PAPER_NOTES). ``None`` when ``a >= 1`` or the discriminant is negative.
    """
    if not _finite(t2_s, a, b) or t2_s < 0 or a < 0 or b < 0:
        return None
    if a >= 1.0:
        return None
    one_a = 1.0 - a
    if a * b == 0.0:
        return _time(t2_s / one_a)
    disc = one_a * one_a - 4.0 * a * b * t2_s
    if disc < 0:
        return None
    # Citardauq form: same root as (1-a - sqrt(disc)) / (2ab) without cancellation.
    return _time(2.0 * t2_s / (one_a + math.sqrt(disc)))


def case3_bound(t2_s: float, n_points: int, zeta_m_s: float, v_m_s: float, fov_width_m: float) -> float | None:
    """Eq. 46: ``T3 = T2 + (2 n zeta T3 / v)(2 zeta T3 / W + 1)``; ``None`` = no finite bound."""
    if not _finite(v_m_s, fov_width_m) or v_m_s <= 0 or fov_width_m <= 0:
        return None
    return spread_root(t2_s, 2.0 * n_points * zeta_m_s / v_m_s, 2.0 * zeta_m_s / fov_width_m)


def escape_time(path_length_m: float, n_points: int, zeta_m_s: float, scout_speed_m_s: float,
                fov_width_m: float) -> float | None:
    """Eq. 29 (corrected like Eq. 48): the escape time T_max of a list.

    ``delta = dL / (v_P/2 - 2 zeta (n - 1))`` (the dimensionally consistent form of Eq. 47;
    Eq. 29's ``v(1 - 2 zeta (n-1))`` mixes a speed with 1), ``a = 2 n zeta / v_P``,
    ``b = 2 zeta / W``. ``None`` = no finite root: the list must be cut.
    """
    v = scout_speed_m_s
    if not _finite(path_length_m, v) or v <= 0:
        return None
    den = v / 2.0 - 2.0 * zeta_m_s * (n_points - 1)
    if den <= 0:
        return None
    return spread_root(path_length_m / den, 2.0 * n_points * zeta_m_s / v, 2.0 * zeta_m_s / fov_width_m)


def clamp_to_battery(t_ub_s: float | None, battery_s: float) -> float | None:
    """The battery check of Sec. V-D: ``T_UB`` when the battery covers it, else ``None``.

    The paper writes ``T_UB <- min(T_UB, battery)``. A battery shorter than the job does not
    make the job shorter: the tanker cannot finish, so there is no bound (the waypoint loop
    cuts the list with ``"battery"`` instead). A NaN battery covers nothing.
    """
    if t_ub_s is None or not (battery_s >= t_ub_s):  # (NaN compares False)
        return None
    return t_ub_s


def guarantee_probability(alpha: float, n: int) -> float:
    """``(1 - alpha)^n``: all n independent speed-quantile events hold (Eq. 22, corrected).

    ``ValueError`` for ``alpha`` outside (0, 1) (or NaN) and for ``n`` not an integer >= 1.
    """
    if not (isinstance(alpha, (int, float, np.number)) and 0.0 < alpha < 1.0):
        raise ValueError(f"alpha = {alpha!r} must lie in (0, 1)")
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1 (the number of points)")
    return (1.0 - float(alpha)) ** int(n)


def service_time_bound(start_m, centres_m, zetas_m_s, speed_m_s: float, *, case: int = 2, overheads_m=None,
                       fov_width_m: float = 84.0, battery_s: float = math.inf) -> float | None:
    """Cheap action duration for the policy env: T_UB of visiting ``centres_m`` in order.

    ``start_m`` (2,), ``centres_m`` (n,2) current mean positions, ``zetas_m_s`` (n,) speed
    quantiles, ``overheads_m`` (n,) turning overheads (default 0: straight legs). Case 1
    ignores ``zetas``. ``None`` when no finite bound exists, and when ``battery_s`` does not
    cover the bound (``clamp_to_battery``). ``ValueError`` naming the argument for a ``case``
    other than 1, 2, 3 and for shapes or lengths that do not match.
    """
    if isinstance(case, bool) or case not in (1, 2, 3):
        raise ValueError(f"case = {case!r} must be 1, 2 or 3")
    start = np.asarray(start_m, dtype=float)
    if start.shape != (2,):
        raise ValueError(f"start_m must be one (e, n) pair, got shape {start.shape}")
    pts = np.asarray(centres_m, dtype=float)
    if pts.size == 0:
        pts = pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"centres_m must be (n, 2) points, got shape {pts.shape}")
    zetas = np.asarray(zetas_m_s, dtype=float).reshape(-1)
    over = np.zeros(len(pts)) if overheads_m is None else np.asarray(overheads_m, dtype=float).reshape(-1)
    n = _same_length(centres_m=pts, zetas_m_s=zetas, overheads_m=over)
    if n == 0:
        return 0.0
    prev = np.vstack([start.reshape(1, 2), pts[:-1]])
    chords = np.hypot(*(pts - prev).T)
    if case == 1:
        b = case1_bounds(chords + over, speed_m_s)
        t = None if b is None else float(b[-1])
    else:
        b = case2_bounds(chords, over, zetas, speed_m_s)
        t = None if b is None else float(b[-1])
        if case == 3 and t is not None:
            t = case3_bound(t, n, float(zetas.max()), speed_m_s, fov_width_m)
    return clamp_to_battery(t, battery_s)
