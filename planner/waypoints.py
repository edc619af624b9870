"""The paper's waypoint-list loop (Sec. V-B to V-D): which fires, in what order, by when.

``build_waypoint_list`` groups the tracks into Steiner zones, starts from the handed-over
fire's zone (or the zone nearest the tanker), and grows the list by nearest insertion
(re-ordered by 2-opt) while, for the whole list,

* a finite T_UB exists (Case 2: v > zeta; Case 3: Eq. 48 has a root)  else ``"no_bound"``,
* TEB <= 1 for every point at its arrival bound (insertion can delay earlier points) else ``"teb"``,
* Case 3: T_UB of every prefix c is at most its escape time T_max^c (Eq. 28-29) else ``"escape"``,
* the battery covers the list (and the way home with ``reserve_return``)  else ``"battery"``,
* a retardant load is left for the point  else ``"capacity"``,
* with ``config.reachable_rule`` on (default off): every point after the first lies inside the
  reachable polygon (Eq. 18) of the tanker at the point before it  else ``"reachable"``;

it stops with ``"exhausted"`` when every zone is in. The first failing candidate is dropped
and the list is cut there (the paper: "until the first time the TEB check fails").

Plans fly their own bounds: the headings, Dubins legs, overheads and bounds of a list are
computed on the aim points the tanker is sent to, not on the fires' current positions. An aim
is where the zone's mean will be when the tanker, flying the legs fitted to the aims, gets
there; ``_Problem.settle`` finds these aims by fixed-point iteration. Flying the returned
points and headings exactly therefore reaches every point by its ``arrival_bound_s``
(tests/planner/test_planner_flown.py flies thousands of random plans).
"""

from __future__ import annotations

import math

import numpy as np

from planner import bounds
from planner.dubins import _length_nb_d, dubins_length, dubins_to_point
from planner.scanning import first_unreachable
from planner.teb import zone_teb
from planner.types import DropPoint, PlannerConfig, TankerState, WaypointPlan
from planner.zones import steiner_zones, tour_order

__all__ = ["build_waypoint_list", "free_leg", "leg_length"]


def _compass(dx: float, dy: float) -> float:
    return math.atan2(dx, dy) % (2.0 * math.pi)


#: Candidate final headings of a leg with a run-in (10-degree grid, plus the chord heading).
_TWO_PI = 2.0 * math.pi
_STEP = math.radians(10.0)
_GRID = tuple(k * _STEP for k in range(36))
_PHI = (math.sqrt(5.0) - 1.0) / 2.0
#: Aim points are settled when each zone's mean is within this of its aim at the flown arrival
#: (a drop footprint is tens of metres); at most this many fits per candidate list.
_AIM_TOL_M = 0.05
_FREE_FITS = 6
_FROZEN_FITS = 10


def leg_length(pose, x: float, y: float, h: float, radius_m: float, run_in_m: float) -> float:
    """Flown length of a leg that passes over ``(x, y)`` with heading ``h``: with a run-in,
    Dubins to the run-in's start (final heading ``h``) plus the straight run-in."""
    run = run_in_m
    if run <= 0.0:
        return dubins_length(pose, (x, y, h), radius_m)
    return dubins_length(pose, (x - run * math.sin(h), y - run * math.cos(h), h), radius_m) + run


def free_leg(pose, x: float, y: float, radius_m: float, run_in_m: float, fix=None,
             hint=None) -> tuple[float | None, float]:
    """``(choice, heading)`` of the shortest leg to ``(x, y)`` with a free heading over it.
    Without a run-in: the closed form (turn-straight or turn-turn). With one: that same path
    when its straight is at least the run-in long (then it is optimal, being optimal
    without the constraint); otherwise the best of a 10-degree grid, refined by golden
    section around it (choice = that heading; ``fix`` = a heading to keep; ``hint`` = a
    heading found for a nearby point: refine around it alone, a quarter of the cost).
    Module-level so that the policy's per-candidate bound (``policy.durations``) flies the
    very same first leg as the plan."""
    if fix is not None:
        return fix, fix
    length, h = dubins_to_point(pose, (x, y), radius_m)
    if run_in_m <= 0.0:
        return None, h
    leg = leg_length(pose, x, y, h, radius_m, run_in_m)
    if leg <= length + 1e-6 * max(1.0, length):
        return None, h
    leg_at = _run_in_legs(pose, x, y, radius_m, run_in_m)
    if hint is not None:
        g = min((leg, h), _refine(leg_at, hint))[1]
        return g, g
    grid = [leg_at(g) for g in _GRID]
    best = (leg, h)
    n = len(grid)
    minima = [k for k in range(n) if grid[k] <= grid[k - 1] and grid[k] <= grid[(k + 1) % n]]
    for k in sorted(minima, key=grid.__getitem__)[:2]:  # the length is multimodal in the heading
        best = min(best, _refine(leg_at, _GRID[k]))
    return best[1], best[1]


def _run_in_legs(pose, x: float, y: float, radius_m: float, run_in_m: float):
    """``h -> leg_length(pose, x, y, h, radius_m, run_in_m)`` for a run-in (``run_in_m > 0``): the
    same operations as ``leg_length`` and ``dubins_length``, with the start pose and the radius
    converted once and one call layer instead of three (a heading search makes ~80 calls)."""
    x0, y0, h0 = float(pose[0]), float(pose[1]), float(pose[2])
    r, run = float(radius_m), run_in_m

    def leg_at(h) -> float:
        gx, gy = float(x - run * math.sin(h)), float(y - run * math.cos(h))
        return _length_nb_d(x0, y0, h0, gx, gy, float(h), math.hypot(gx - x0, gy - y0), r) + run

    return leg_at


def _refine(leg_at, g0: float) -> tuple[float, float]:
    """Golden-section search for the best heading within one grid step of ``g0`` (``leg_at``:
    heading -> leg length, from ``_run_in_legs``)."""
    lo, hi = g0 - _STEP, g0 + _STEP
    for _ in range(10):
        a, b = hi - _PHI * (hi - lo), lo + _PHI * (hi - lo)
        if leg_at(a) < leg_at(b):
            hi = b
        else:
            lo = a
    cands = [g0 % _TWO_PI, (0.5 * (lo + hi)) % _TWO_PI]
    return min((leg_at(g), g) for g in cands)


class _Problem:
    """Per-call scratch: zones, their kinematics and lazily computed speed quantiles."""

    def __init__(self, targets, tanker: TankerState, now_s: float, config: PlannerConfig, first_id):
        self.targets, self.tanker, self.cfg = targets, tanker, config
        self.delay_s = max(0.0, tanker.available_at_s - now_s)
        self.v = tanker.speed_m_s(config.speed_source)
        self.radius = tanker.turn_radius_m(self.v)
        self.run_in = float(config.run_in_m)
        pos = np.array([t.position_m for t in targets], dtype=float).reshape(-1, 2)
        vel = np.array([t.velocity_m_s for t in targets], dtype=float).reshape(-1, 2)
        first = None
        if first_id is not None:
            first = next((i for i, t in enumerate(targets) if t.id == first_id), None)
            if first is None:
                raise ValueError(f"first_id {first_id} is not among the targets")
        anchor = pos[first] if first is not None else tanker.position_m
        seeds = np.argsort(np.hypot(*(pos - anchor).T), kind="stable")
        if first is not None:
            seeds = np.concatenate([[first], seeds[seeds != first]])
        self.zones = steiner_zones(pos, config.steiner_delta_m, seeds)
        self.fixed_first = first is not None
        self.centres = np.array([z.centre_m for z in self.zones])
        # each zone's mean velocity: its members' sum in target order from 0.0 (as np.bincount adds
        # them up), over their count
        label = [0] * len(targets)
        for k, z in enumerate(self.zones):
            for i in z.members:
                label[i] = k
        sums = [[0.0, 0.0] for _ in self.zones]
        for (vx, vy), k in zip(vel.tolist(), label):
            sums[k][0] += vx
            sums[k][1] += vy
        self.vel = np.array([[sx / len(z.members), sy / len(z.members)] for (sx, sy), z in zip(sums, self.zones)],
                            dtype=float).reshape(-1, 2)
        self._zeta: dict[int, float] = {}
        self._times: dict[int, float] = {}  # each zone's last aim time (warm start)
        self._memo: dict = {}
        self.settle_miss_m = 0.0
        self.skipped: tuple[int, ...] = ()

    def zeta(self, z: int) -> float:
        """Zone speed quantile: each of m members at level ``1-(1-alpha)^(1/m)``, so the
        zone (whose velocity is the members' mean) is within it with probability >= 1-alpha."""
        if z not in self._zeta:
            members = self.zones[z].members
            a = 1.0 - (1.0 - self.cfg.alpha) ** (1.0 / len(members))
            self._zeta[z] = max(float(self.targets[i].speed_quantile(a)) for i in members)
        return self._zeta[z]

    def geometry(self, pts, frozen=None, hint=None):
        """Flown leg lengths (Dubins, plus the run-in), turning overheads (flown length minus
        the straight chord) and headings of the legs through ``pts`` (k, 2), in order, from
        the tanker's pose: the legs the tanker flies when it is sent to exactly these points.

        Also returns the discrete choices made (per interior point the index of its heading
        candidate; for the last point its searched heading, or ``None`` for the closed form);
        ``frozen`` replays such choices on new points, ``hint`` is a last heading to refine
        (see ``settle``)."""
        tk = self.tanker
        pose = (float(tk.position_m[0]), float(tk.position_m[1]), float(tk.heading_rad))
        k = len(pts)
        lengths, over, headings = np.empty(k), np.empty(k), np.empty(k)
        choices = []
        for i in range(k):
            x, y = float(pts[i, 0]), float(pts[i, 1])
            fix = None if frozen is None else frozen[i]
            nxt = (float(pts[i + 1, 0]), float(pts[i + 1, 1])) if i + 1 < k else None
            key = (pose, x, y, nxt, fix, None if nxt else hint)  # legs repeat across fits: memoise
            leg = self._memo.get(key)
            if leg is None:
                if nxt is not None:
                    j, h = self._interior(pose, x, y, *nxt, fix)
                else:
                    j, h = self._free(pose, x, y, fix, hint)
                leg = self._memo[key] = (j, h, self._leg(pose, x, y, h))  # what flying (x, y, h) costs
            j, h, lengths[i] = leg
            choices.append(j)
            over[i] = max(lengths[i] - math.hypot(x - pose[0], y - pose[1]), 0.0)
            headings[i] = h
            pose = (x, y, h)
        return lengths, over, headings, choices

    def settle(self, route):
        """Aim points the tanker can fly to on time: ``aim_k = centre_k + u_k e_k`` where ``e_k``
        is the arrival at ``aim_k`` of a tanker flying the legs fitted to the aims themselves.

        Fixed-point iteration: aim at the times ``e``, fit headings and Dubins legs on those
        aims, fly them (``delay + cumulative length / v``) and take the flown times as the next
        ``e``, until every zone's mean is within ``_AIM_TOL_M`` of its aim when the tanker gets
        there. The map contracts by about fire speed / tanker speed per step. Later fits refine
        the last point's searched heading around the previous fit's instead of searching again
        (cheaper, and the choice sticks). Still, a discrete heading choice can flip between two
        fits, and a Dubins length can jump (a goal a few metres off the line needs a loop); so
        after ``_FREE_FITS`` fits the choices of each fit seen are frozen in turn (the rules
        still follow the new points: a chord heading stays on its chord) and iterated up to
        ``_FROZEN_FITS`` more times. Zones seen in an earlier candidate start from their last
        aim time (so an unchanged prefix of the list keeps its aims and its memoised legs).

        The fit with the smallest aim miss is returned. Whether or not it settled, its legs,
        headings and flown times belong to its aims (that fit was made on them), so bounds
        built on them hold for the points the tanker is sent to; the miss left, per point
        ``|u_k| |flown_k - e_k|``, is an aiming error that ``evaluate`` adds to the TEB.
        Returns ``(aims, e, flown, lengths, overheads, headings, miss_m)``.
        """
        c, u = self.centres[route], self.vel[route]
        speed = np.hypot(u[:, 0], u[:, 1])
        best = None
        seen = []

        def fit(e, frozen, hint=None):
            nonlocal best
            aims = c + u * e[:, None]
            lengths, over, headings, choices = self.geometry(aims, frozen, hint)
            flown = self.delay_s + np.cumsum(lengths) / self.v
            miss = speed * np.abs(flown - e)
            worst = float(miss.max())
            if best is None or worst < best[0]:
                best = (worst, aims, e, flown, lengths, over, headings, miss)
            return worst <= _AIM_TOL_M, flown, choices

        e = np.array([self._times.get(z, self.delay_s) for z in route])
        hint = None
        for _ in range(_FREE_FITS):
            done, e, choices = fit(e, None, hint)
            if done:
                break
            hint = choices[-1]  # a searched last heading: later fits refine it locally
            if choices not in seen:
                seen.append(choices)
        else:
            start = best[3]
            for frozen in seen:
                e = start
                for _ in range(_FROZEN_FITS):
                    done, e, _ = fit(e, frozen)
                    if done:
                        break
                if done:
                    break
        self._times.update(zip(route, best[2]))
        self.settle_miss_m = best[0]
        return best[1:]

    def _leg(self, pose, x: float, y: float, h: float) -> float:
        return leg_length(pose, x, y, h, self.radius, self.run_in)

    def _free(self, pose, x: float, y: float, fix=None, hint=None) -> tuple[float | None, float]:
        return free_leg(pose, x, y, self.radius, self.run_in, fix, hint)

    def _interior(self, pose, x: float, y: float, nx: float, ny: float, fix=None) -> tuple[int, float]:
        """``(candidate index, heading)`` over an interior point: the best of the bisector
        (previous -> next), the incoming chord and the outgoing chord, judged by this leg plus
        a free-heading next leg (37 % shorter T_UB per point than the bisector alone on the
        paper's fires); ``fix`` = the candidate to take."""
        cands = (_compass(nx - pose[0], ny - pose[1]), _compass(x - pose[0], y - pose[1]), _compass(nx - x, ny - y))
        if fix is not None:
            return fix, cands[fix]
        best = (math.inf, 0, 0.0)
        for j, h in enumerate(cands):
            leg = self._leg(pose, x, y, h)
            # the next leg judged by its free-heading closed form (with a run-in, a lower bound
            # of it: the grid search for every candidate cost 10x the planning time)
            total = leg + dubins_to_point((x, y, h), (nx, ny), self.radius)[0]
            if total < best[0]:
                best = (total, j, h)
        return best[1], best[2]

    def evaluate(self, route):
        """``(reason or None, plan pieces)`` for a candidate route.

        Every per-point bound is the largest of: the time the tanker flying the returned aims
        and headings exactly gets there (Case 1's bound itself); the time the aim was set for
        (later only for an aim that did not settle); and, in Cases 2-3, the chained intercept
        bound with the speed quantiles (chords between the zones' current means, each leg's
        overhead from the flown legs), which holds with probability >= (1-alpha)^n for the
        tanker intercepting the true fires (module ``bounds``).
        """
        cfg, n = self.cfg, len(route)
        aims, exp, flown, lengths, over, headings, miss = self.settle(route)
        # an aim that did not settle may be met early (flown < e): the bound covers e as well
        arr = np.maximum.accumulate(np.maximum(flown, exp))
        if cfg.case != 1:
            zetas = np.array([self.zeta(z) for z in route])
            cs = np.vstack([self.tanker.position_m.reshape(1, 2), self.centres[route]])
            d = cs[1:] - cs[:-1]  # np.diff
            chain = bounds.case2_bounds(np.hypot(d[:, 0], d[:, 1]), over, zetas, self.v, self.delay_s)
            if chain is None:
                return "no_bound", None
            arr = np.maximum(chain, arr)
        if cfg.case == 3:
            zmax = float(zetas.max())
            c3 = [bounds.case3_bound(float(b), n, zmax, self.v, cfg.fov_width_m) for b in arr]
            if any(c is None for c in c3):
                return "no_bound", None
            arr = np.array(c3)
            cum = np.cumsum(lengths)
            for c in range(n):
                t_max = bounds.escape_time(float(cum[c]), n, zmax, cfg.scout_speed_m_s, cfg.fov_width_m)
                if t_max is None or arr[c] > t_max:
                    return "escape", None
        # an aim the mean fire misses by b (unsettled aims) spends (b / r)^2 of the TEB budget:
        # E|q - aim|^2 = trace P + b^2 in the position form
        tebs = [zone_teb([self.targets[i] for i in self.zones[z].members], float(arr[j]), cfg)
                + (float(miss[j]) / cfg.teb_radius_m) ** 2 for j, z in enumerate(route)]
        if max(tebs) > 1.0:
            return "teb", None
        need = float(arr[-1]) - self.delay_s
        home = self.tanker.home_m
        if cfg.reserve_return and home is not None:
            last = (float(aims[-1, 0]), float(aims[-1, 1]), float(headings[-1]))
            need += dubins_to_point(last, (float(home[0]), float(home[1])), self.radius)[0] / self.v
        if bounds.clamp_to_battery(need, self.tanker.battery_time_left_s) is None:
            return "battery", None
        return None, (arr, exp, tebs, headings, float(lengths.sum()), aims)


def _plan(prob: _Problem, route, pieces, reason) -> WaypointPlan:
    tk, cfg = prob.tanker, prob.cfg
    if not route:
        # no list: no bound when the tanker cannot reach the first point or not on its battery
        t_ub = None if reason in ("no_bound", "battery") else 0.0
        return WaypointPlan((), t_ub, 1.0, reason, (), 0.0, tk.id, prob.skipped)
    arr, exp, tebs, headings, length, aims = pieces
    pts = []
    order: list[int] = []
    for j, z in enumerate(route):
        aim = aims[j]
        ids = tuple(int(prob.targets[i].id) for i in prob.zones[z].members)
        order.extend(ids)
        pts.append(DropPoint(float(aim[0]), float(aim[1]), ids, float(arr[j]), float(tebs[j]),
                             float(exp[j]), float(headings[j])))
    return WaypointPlan(tuple(pts), float(arr[-1]), bounds.guarantee_probability(cfg.alpha, len(route)),
                        reason, tuple(order), length, tk.id, prob.skipped)


def _finite_targets(targets):
    """Targets with finite means, and the ids of those left out (bad input is dropped, not fatal)."""
    good, skipped = [], []
    for t in targets:
        p, v = np.asarray(t.position_m, dtype=float), np.asarray(t.velocity_m_s, dtype=float)
        if p.shape == (2,) and v.shape == (2,) and all(map(math.isfinite, p.tolist() + v.tolist())):
            good.append(t)
        else:
            skipped.append(int(t.id))
    return good, tuple(skipped)


def _unreachable(prob: _Problem, aims) -> bool:
    """The paper's scanning rule on the aims the tanker is sent to (``planner.scanning``)."""
    tk, cfg = prob.tanker, prob.cfg
    return first_unreachable(tk.position_m, tk.heading_rad, aims, tk.v_min_m_s, tk.v_max_m_s, tk.omega_max_rad_s,
                             prob.v, cfg.reachable_rule, cfg.reachable_dt_s) is not None


def build_waypoint_list(targets, tanker: TankerState, *, now_s: float = 0.0, config: PlannerConfig | None = None,
                        first_id: int | None = None) -> WaypointPlan:
    """Build one tanker's waypoint list from the tracks (see the module docstring).

    ``targets``: ``PlannerTarget``s whose estimates refer to ``now_s``; ``first_id``: the fire
    the scout handed over, kept as the first stop. Times in the plan are seconds after
    ``now_s`` and include waiting until ``tanker.available_at_s``. A plan with zero points is
    a valid answer (the first point failed: recruit another tanker).
    """
    cfg = config or PlannerConfig()
    targets, skipped = _finite_targets(targets)
    if not targets:
        return WaypointPlan((), 0.0, 1.0, "exhausted", (), 0.0, tanker.id, skipped)
    prob = _Problem(targets, tanker, now_s, cfg, first_id)
    prob.skipped = skipped
    cap = tanker.loads_remaining if cfg.max_points is None else min(tanker.loads_remaining, cfg.max_points)
    if cap <= 0:
        return _plan(prob, [], None, "capacity")
    nz = len(prob.zones)
    if prob.fixed_first:
        first = 0
    else:
        first = int(np.argmin(np.hypot(*(prob.centres - tanker.position_m).T)))
    route, pieces = [], None
    dmin = np.full(nz, np.inf)
    left = np.ones(nz, dtype=bool)
    cand = first
    while True:
        trial = route + [cand]
        if len(trial) >= 2:
            start = tanker.position_m
            sub = tour_order(start, prob.centres[trial], fixed_first=prob.fixed_first)
            trial = [trial[i] for i in sub]
        reason, got = prob.evaluate(trial)
        if reason is None and cfg.reachable_rule != "off" and len(trial) >= 2 and _unreachable(prob, got[5]):
            reason = "reachable"  # checked after TEB: this cut is the polygon's alone
        if reason is not None:
            return _plan(prob, route, pieces, reason)
        route, pieces = trial, got
        left[cand] = False
        if not left.any():
            return _plan(prob, route, pieces, "exhausted")
        if len(route) >= cap:
            return _plan(prob, route, pieces, "capacity")
        dmin = np.minimum(dmin, np.hypot(*(prob.centres - prob.centres[cand]).T))
        cand = int(np.argmin(np.where(left, dmin, np.inf)))
