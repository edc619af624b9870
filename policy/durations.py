"""Action durations of the high level: the ONE place where the low level's T_UB enters.

The paper (Sec. IV-D, V-D) takes the duration of an exploit from the planner's service-time
upper bound T_UB. Everything in `policy` that needs a tanker's service time calls
:func:`service_time_bound` (scalar, the reference) or :func:`service_time_bounds` (the same
formula vectorised over many fires, for the action features; a test checks they agree).

The intercept part is the planner's Case 2 (``planner.bounds.case2_bounds``, Eq. 24-25 with the
conservative closed form of Eq. 27): a tanker that waits ``w`` s (busy, or flying to the airbase
and reloading) and then flies at ``v`` reaches a target whose speed stays below its
alpha-quantile ``zeta`` within ``w + (|d| + zeta w) / (v - zeta)`` (the target drifts while the
tanker waits). The scalar bound IS ``planner.bounds.case2_bounds`` on a one-point list; the
planner has no vectorised form, so :func:`case2_one_point_bounds` writes that one-point case
once over arrays (tests/policy/test_policy_durations.py checks it against ``case2_bounds``
element by element, bit for bit). The compiled encoder (``policy.relative._encode_v2_py``) holds
the only other copy, tested bit-equal to :func:`service_time_bounds` through the action features.
The planner's per-candidate bound (:func:`first_point_bounds` / :func:`planner_service_bounds`,
readable, numpy) has one compiled form, :func:`planner_bound_nb` (same operations, bit-equal,
tests/policy/test_policy_fast_bounds.py), which the encoder's kernel calls for acting and training.
The tanker's choice is the planner's greedy rule (smallest bound). Scout travel is straight
flight at cruise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.stats import norm

from planner.bounds import case2_bounds
from planner.dubins import dubins_length_nb, dubins_lengths, dubins_to_point_nb, dubins_to_points
from planner.types import PlannerConfig
from planner.waypoints import free_leg, leg_length

__all__ = ["TeamModel", "service_time_bound", "service_time_bounds", "case2_one_point_bounds", "choose_tanker",
           "exploit_duration_estimate", "exploit_duration_estimates", "first_point_bounds", "planner_service_bounds",
           "planner_service_bounds_fast", "planner_constants", "planner_bound_nb", "first_point_bound_nb",
           "tanker_rows"]


@dataclass(frozen=True)
class TeamModel:
    """The agents' kinematics and timings the policy level needs (from a scenario)."""

    scout_speed_m_s: float
    observe_time_s: float
    tanker_speed_m_s: float
    reload_time_s: float
    capacity_drops: int
    airbase_e_m: float
    airbase_n_m: float
    alpha: float
    z_alpha: float  # standard-normal (1 - alpha)-quantile for the speed bound
    gamma_per_s: float
    # The planner's view (issue 14), used when the tankers carry a heading (``TankerInfo.heading_rad``):
    planner: PlannerConfig | None = None
    tanker_radius_m: float = 0.0  # the planner's effective turn radius at cruise (L1 factor included)
    tanker_battery_s: float = math.inf
    # The speed std a fire's track has after the scout's observation (the hand-over's): the
    # environment's analytic model (policy.discrete_event, 1 Hz looking angles over observe_time_s).
    observed_speed_std_m_s: float = math.inf

    @classmethod
    def from_scenario(cls, sc) -> TeamModel:
        return cls(
            scout_speed_m_s=sc.scouts.cruise_speed_m_s,
            observe_time_s=sc.scouts.observe_time_s,
            tanker_speed_m_s=sc.tankers.cruise_speed_m_s,
            reload_time_s=sc.tankers.reload_time_s,
            capacity_drops=sc.tankers.capacity_drops,
            airbase_e_m=sc.site.airbase_e_m,
            airbase_n_m=sc.site.airbase_n_m,
            alpha=sc.mission.alpha,
            z_alpha=float(norm.ppf(1.0 - sc.mission.alpha)),
            gamma_per_s=sc.mission.gamma_per_s,
            planner=PlannerConfig.from_scenario(sc),
            tanker_radius_m=_effective_radius_m(sc),
            tanker_battery_s=sc.tankers.battery_s,
            observed_speed_std_m_s=_observed_speed_std(sc),
        )


def _observed_speed_std(sc, rate_hz: float = 1.0) -> float:
    """Least-squares slope std of N = observe_time * rate overhead looking-angle fixes (see
    policy.discrete_event); ``inf`` with fewer than two."""
    n = int(sc.scouts.observe_time_s * rate_hz)
    if n < 2:
        return math.inf
    return sc.scouts.altitude_m * sc.scouts.angle_noise_rad * math.sqrt(12.0 / (n * (n * n - 1))) * rate_hz


def _effective_radius_m(sc) -> float:
    from models.aircraft import turn_radius_m

    from .dispatch import L1_TURN_FACTOR  # (policy.dispatch imports this module's package, not this module)

    return turn_radius_m(sc.tankers.cruise_speed_m_s, sc.tankers.bank_max_deg) * L1_TURN_FACTOR


def _start(tanker, now_s: float, team: TeamModel) -> tuple[float, float, float]:
    """When and where the tanker can begin flying to a new target (after waiting/reloading)."""
    t0 = max(now_s, tanker.free_at_s)
    e, n = tanker.e_m, tanker.n_m
    if tanker.loads_left <= 0:
        t0 += math.hypot(team.airbase_e_m - e, team.airbase_n_m - n) / team.tanker_speed_m_s
        t0 += team.reload_time_s
        e, n = team.airbase_e_m, team.airbase_n_m
    return t0, e, n


def _zeta(speed_m_s, speed_std_m_s, team: TeamModel):
    """alpha-quantile of the target's speed (normal approximation of the speed estimate)."""
    return np.maximum(speed_m_s, 0.0) + team.z_alpha * np.maximum(speed_std_m_s, 0.0)


def service_time_bound(tanker, target_e_m: float, target_n_m: float, speed_m_s: float,
                       speed_std_m_s: float, now_s: float, team: TeamModel) -> float:
    """T_UB (s from ``now_s``) for ``tanker`` to service one target: wait/reload + Case-2 intercept.

    ``inf`` when no finite bound exists (target quantile speed >= tanker speed).
    """
    t0, e, n = _start(tanker, now_s, team)
    wait = t0 - now_s
    d = math.hypot(target_e_m - e, target_n_m - n)
    zeta = float(_zeta(speed_m_s, speed_std_m_s, team))
    b = case2_bounds([d], [0.0], [zeta], team.tanker_speed_m_s, t0_s=wait)
    return math.inf if b is None else float(b[-1])


def case2_one_point_bounds(dist_m: np.ndarray, zeta_m_s: np.ndarray, v_m_s: float, wait_s: np.ndarray) -> np.ndarray:
    """``case2_bounds([d], [0], [zeta], v, t0_s=wait)[-1]`` over arrays; ``inf`` where it has no bound.

    The planner's chain for one straight leg: start ``b = wait``, close ``d + zeta b`` at
    ``v - zeta``, so ``wait + (d + zeta wait) / (v - zeta)``, in the same operation order (bit-equal).
    Inputs here are never NaN or negative (distances, quantile speeds, waits >= 0).
    """
    ok = v_m_s > zeta_m_s
    margin = np.where(ok, v_m_s - zeta_m_s, 1.0)
    return np.where(ok, wait_s + (dist_m + zeta_m_s * wait_s) / margin, np.inf)


def service_time_bounds(tankers, e_m: np.ndarray, n_m: np.ndarray, speed_m_s: np.ndarray, speed_std_m_s: np.ndarray,
                        now_s: np.ndarray, team: TeamModel) -> np.ndarray:
    """Vectorised :func:`service_time_bound` minimised over ``tankers``: one T_UB per target.

    Target ``j`` is ready for service at ``now_s[j]``; the result counts from there.
    """
    best = np.full(len(e_m), np.inf)
    v = team.tanker_speed_m_s
    zeta = _zeta(speed_m_s, speed_std_m_s, team)
    for tk in tankers:
        t0 = np.maximum(now_s, tk.free_at_s)
        e, n = tk.e_m, tk.n_m
        if tk.loads_left <= 0:  # as _start: fly home, reload, start from the airbase
            t0 = t0 + math.hypot(team.airbase_e_m - e, team.airbase_n_m - n) / v + team.reload_time_s
            e, n = team.airbase_e_m, team.airbase_n_m
        best = np.minimum(best, case2_one_point_bounds(np.hypot(e_m - e, n_m - n), zeta, v, t0 - now_s))
    return best


def choose_tanker(tankers, target_e_m: float, target_n_m: float, speed_m_s: float, speed_std_m_s: float,
                  now_s: float, team: TeamModel) -> tuple[int, float]:
    """Greedy allocation (paper Sec. V-C): the tanker with the smallest T_UB; ``(index, t_ub_s)``."""
    best, best_t = -1, math.inf
    for k, tk in enumerate(tankers):
        t = service_time_bound(tk, target_e_m, target_n_m, speed_m_s, speed_std_m_s, now_s, team)
        if t < best_t:
            best, best_t = k, t
    return best, best_t


def exploit_duration_estimate(scout_e_m: float, scout_n_m: float, fire, tankers, now_s: float,
                              team: TeamModel) -> tuple[float, float]:
    """``(travel_s, service_s)`` the deciding scout can expect for exploiting ``fire``.

    travel: straight flight at cruise speed; service: the best tanker's T_UB counted from the
    end of the observation. Uses only the team's knowledge (estimates, tanker states).
    """
    travel_s = math.hypot(fire.e_m - scout_e_m, fire.n_m - scout_n_m) / team.scout_speed_m_s
    t_ready = now_s + travel_s + team.observe_time_s
    if not tankers:
        return travel_s, math.inf
    if team.planner is not None and all(tk.heading_rad is not None for tk in tankers):
        b = planner_service_bounds(tankers, np.array([fire.e_m]), np.array([fire.n_m]), np.array([fire.speed_m_s]),
                                   np.array([fire.speed_std_m_s]), np.array([t_ready]), team)
        return travel_s, float(b[0])
    _, t_ub = choose_tanker(tankers, fire.e_m, fire.n_m, fire.speed_m_s, fire.speed_std_m_s, t_ready, team)
    return travel_s, t_ub


def exploit_duration_estimates(scout_e_m: float, scout_n_m: float, e_m, n_m, speed, speed_std, tankers, now_s: float,
                               team: TeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`exploit_duration_estimate` over fires given as arrays."""
    travel = np.hypot(e_m - scout_e_m, n_m - scout_n_m) / team.scout_speed_m_s
    if not tankers:
        return travel, np.full(len(e_m), np.inf)
    ready = now_s + travel + team.observe_time_s
    if team.planner is not None and all(tk.heading_rad is not None for tk in tankers):
        return travel, planner_service_bounds(tankers, e_m, n_m, speed, speed_std, ready, team)
    return travel, service_time_bounds(tankers, e_m, n_m, speed, speed_std, ready, team)


def _spread_roots(t2: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``planner.bounds.spread_root`` over arrays (``inf`` = no root), same operations."""
    one_a = 1.0 - a
    ab = a * b
    disc = one_a * one_a - 4.0 * ab * t2
    ok = (a < 1.0) & (disc >= 0.0)
    root = np.where(ab == 0.0, t2 / np.where(one_a > 0, one_a, 1.0),
                    2.0 * t2 / (one_a + np.sqrt(np.maximum(disc, 0.0))))
    return np.where(ok, root, np.inf)


def first_point_bounds(e_m: np.ndarray, n_m: np.ndarray, zeta_m_s: np.ndarray, tanker_pose, delay_s: np.ndarray,
                       v_m_s: float, radius_m: float, config: PlannerConfig, *, loads: int = 1,
                       battery_left_s: float = math.inf, home_m=None) -> np.ndarray:
    """The planner's bound on a one-point list, per candidate fire, for one tanker: ``inf`` where
    ``planner.build_waypoint_list`` would give no point (no bound, escape, battery, no load).

    What ``build_waypoint_list([fire], tanker)`` computes for its first point when the fire's mean
    does not move during the flight (its aim is its mean; tests/policy/test_policy_durations.py
    checks equality with the planner over random tanker states and fires): the leg is the
    planner's own first leg (``planner.waypoints.free_leg``: Dubins with the effective turn radius,
    free heading, run-in), flown after ``delay_s``; the bound is the larger of that flight and the
    Case-2 intercept chain with the leg's overhead; Case 3 adds the spread (Eq. 46) and the
    escape check (Eq. 29); the battery covers it plus the way home (``reserve_return``).
    The TEB check is not part of a bound (it decides whether the estimate is good enough).
    Vectorised over the candidates (``planner.dubins.dubins_to_points`` / ``dubins_lengths``).
    """
    e_m, n_m = np.asarray(e_m, dtype=float), np.asarray(n_m, dtype=float)
    zeta = np.asarray(zeta_m_s, dtype=float)
    k = len(e_m)
    delay = np.asarray(delay_s, dtype=float)
    if loads <= 0 or k == 0:
        return np.full(k, np.inf)
    pose = (float(tanker_pose[0]), float(tanker_pose[1]), float(tanker_pose[2]))
    run_in = float(config.run_in_m)
    # planner.waypoints.free_leg, vectorised: the closed-form free-heading path, whose leg (with
    # the run-in) is kept when its straight covers the run-in; the rare rest goes to free_leg itself.
    base, heads = dubins_to_points(pose[0], pose[1], pose[2], e_m, n_m, radius_m)
    if run_in > 0.0:
        lengths = dubins_lengths(pose[0], pose[1], pose[2], e_m - run_in * np.sin(heads),
                                 n_m - run_in * np.cos(heads), heads, radius_m) + run_in
        search = ~(lengths <= base + 1e-6 * np.maximum(1.0, base))
    else:
        lengths = dubins_lengths(pose[0], pose[1], pose[2], e_m, n_m, heads, radius_m)
        search = np.zeros(k, dtype=bool)
    for j in np.flatnonzero(search):
        x, y = float(e_m[j]), float(n_m[j])
        _, h = free_leg(pose, x, y, radius_m, run_in)
        lengths[j], heads[j] = leg_length(pose, x, y, h, radius_m, run_in), h
    chord = np.hypot(e_m - pose[0], n_m - pose[1])
    over = np.maximum(lengths - chord, 0.0)
    arr = delay + lengths / v_m_s  # Case 1: the flight itself
    if config.case != 1:
        start = delay + over / v_m_s
        ok = v_m_s > zeta
        chain = np.where(ok, start + (chord + zeta * start) / np.where(ok, v_m_s - zeta, 1.0), np.inf)
        arr = np.maximum(chain, arr)
    if config.case == 3:
        arr = _spread_roots(arr, 2.0 * zeta / v_m_s, 2.0 * zeta / config.fov_width_m)
        vs, w = config.scout_speed_m_s, config.fov_width_m
        t_max = _spread_roots(lengths / (vs / 2.0), 2.0 * zeta / vs, 2.0 * zeta / w)
        arr = np.where(np.isinf(t_max) | (arr > t_max), np.inf, arr)  # no escape root: the list is cut
    need = arr - delay
    if config.reserve_return and home_m is not None:
        chord_home = np.hypot(e_m - float(home_m[0]), n_m - float(home_m[1]))
        # any free-heading Dubins path to a point is at most d + r + 4 pi r long (CS: arc + straight;
        # CC inside both circles: two arcs): when even that fits the battery, the exact leg is not needed
        sure = ~np.isfinite(arr) | (battery_left_s >= need + (chord_home + radius_m * (1.0 + 4.0 * math.pi)) / v_m_s)
        if sure.all():
            return arr
        back = np.zeros(k)
        todo = ~sure
        back[todo] = dubins_to_points(e_m[todo], n_m[todo], heads[todo], float(home_m[0]), float(home_m[1]),
                                      radius_m)[0]
        need = need + back / v_m_s
    return np.where(battery_left_s >= need, arr, np.inf)


def _zeta_planner(speed_m_s, speed_std_m_s, alpha: float):
    """The planner's speed quantile of a one-fire zone (``LinearGaussianTarget.speed_quantile``
    with an isotropic velocity covariance ``speed_std^2 I``)."""
    return np.maximum(speed_m_s, 0.0) + math.sqrt(-2.0 * math.log(alpha)) * np.maximum(speed_std_m_s, 0.0)


def planner_service_bounds(tankers, e_m, n_m, speed_m_s, speed_std_m_s, now_s, team: TeamModel) -> np.ndarray:
    """Per-candidate T_UB feature with the planner's bound (:func:`first_point_bounds`), the best
    tanker's. ``tankers``: ``TankerInfo`` with ``heading_rad`` (their pose when next available at
    ``free_at_s``); ``now_s[j]``: when fire ``j`` is ready for service; counts from there."""
    cfg = team.planner
    # the exploit observes the fire before the hand-over: the planner then sees at most the observed std
    std = np.minimum(np.asarray(speed_std_m_s, dtype=float), team.observed_speed_std_m_s)
    zeta = _zeta_planner(np.asarray(speed_m_s, dtype=float), std, cfg.alpha)
    now = np.asarray(now_s, dtype=float)
    best = np.full(len(e_m), np.inf)
    home = (team.airbase_e_m, team.airbase_n_m)
    for tk in tankers:
        b = first_point_bounds(e_m, n_m, zeta, (tk.e_m, tk.n_m, tk.heading_rad), np.maximum(tk.free_at_s - now, 0.0),
                               team.tanker_speed_m_s, team.tanker_radius_m, cfg, loads=tk.loads_left,
                               battery_left_s=tk.battery_left_s, home_m=home)
        best = np.minimum(best, b)
    return best


# ---------------------------------------------------------------------- compiled form
# ``planner_service_bounds`` (above) is the readable reference. The prediction budget (issue 14:
# <= 0.02 s per ~900-decision episode) does not allow numpy's per-operation overhead on ~20-60
# candidates x 2 tankers, so the same operations, in the same order, run as one compiled loop over
# all (tanker, candidate) pairs. tests/policy/test_policy_fast_bounds.py holds it bit-equal to
# ``planner_service_bounds`` / ``first_point_bounds``; the rare candidate whose closed-form leg
# does not cover the run-in (``free_leg``'s heading search, plain Python) is flagged by the kernel
# and computed by ``first_point_bounds`` itself.


def planner_constants(team: TeamModel) -> np.ndarray:
    """The float constants of :func:`_service_bounds_kernel` (``team.planner`` must be set)."""
    cfg = team.planner
    return np.array([team.tanker_speed_m_s, team.tanker_radius_m, float(cfg.run_in_m), float(cfg.case),
                     cfg.scout_speed_m_s, cfg.fov_width_m, 1.0 if cfg.reserve_return else 0.0,
                     team.airbase_e_m, team.airbase_n_m, team.observed_speed_std_m_s,
                     math.sqrt(-2.0 * math.log(cfg.alpha))], dtype=float)


@numba.njit(cache=True, inline="always")
def _spread_root_nb(t2, a, b):
    """:func:`_spread_roots` on one element (same operations)."""
    one_a = 1.0 - a
    ab = a * b
    disc = one_a * one_a - 4.0 * ab * t2
    if not (a < 1.0 and disc >= 0.0):
        return math.inf
    if ab == 0.0:
        return t2 / (one_a if one_a > 0 else 1.0)
    return 2.0 * t2 / (one_a + math.sqrt(max(disc, 0.0)))


@numba.njit(cache=True)
def first_point_bound_nb(e, n, zeta, px, py, ph, delay, battery, pc):
    """:func:`first_point_bounds` for one fire and one tanker with loads (``pc``: :func:`planner_constants`):
    ``(bound_s, search)``; ``search``: the closed-form leg does not cover the run-in, the bound is not
    computed here (``free_leg`` searches the heading)."""
    v, r, run_in, case, vs, w = pc[0], pc[1], pc[2], pc[3], pc[4], pc[5]
    base, head = dubins_to_point_nb(px, py, ph, e, n, r)
    if run_in > 0.0:
        length = dubins_length_nb(px, py, ph, e - run_in * math.sin(head), n - run_in * math.cos(head), head,
                                  r) + run_in
        if not (length <= base + 1e-6 * max(1.0, base)):
            return math.inf, True
    else:
        length = dubins_length_nb(px, py, ph, e, n, head, r)
    chord = math.hypot(e - px, n - py)
    over = max(length - chord, 0.0)
    arr = delay + length / v
    if case != 1.0:
        start = delay + over / v
        chain = start + (chord + zeta * start) / (v - zeta) if v > zeta else math.inf
        arr = max(chain, arr)
    if case == 3.0:
        arr = _spread_root_nb(arr, 2.0 * zeta / v, 2.0 * zeta / w)
        t_max = _spread_root_nb(length / (vs / 2.0), 2.0 * zeta / vs, 2.0 * zeta / w)
        if math.isinf(t_max) or arr > t_max:
            arr = math.inf
    need = arr - delay
    if pc[6] != 0.0:  # reserve_return: the battery must also bring it home
        chord_home = math.hypot(e - pc[7], n - pc[8])
        if not math.isfinite(arr) or battery >= need + (chord_home + r * (1.0 + 4.0 * math.pi)) / v:
            return arr, False
        need = need + dubins_to_point_nb(e, n, head, pc[7], pc[8], r)[0] / v
    return (arr if battery >= need else math.inf), False


@numba.njit(cache=True)
def planner_bound_nb(e, n, speed, speed_std, ready, tk, pc):
    """:func:`planner_service_bounds` for one fire, ready for service at ``ready`` (``tk``:
    :func:`tanker_rows`): ``(best bound, searched)``; ``searched``: some tanker's leg needs the
    heading search, so the best bound is not complete (the caller computes this fire again)."""
    zeta = max(speed, 0.0) + pc[10] * max(min(speed_std, pc[9]), 0.0)
    best, searched = math.inf, False
    for k in range(tk.shape[0]):
        if tk[k, 3] <= 0:  # no load: no point (first_point_bounds' ``loads <= 0``)
            continue
        b, s = first_point_bound_nb(e, n, zeta, tk[k, 0], tk[k, 1], tk[k, 4], max(tk[k, 2] - ready, 0.0), tk[k, 5],
                                    pc)
        if s:
            searched = True
        else:
            best = min(best, b)
    return best, searched


@numba.njit(cache=True)
def _service_bounds_kernel(e, n, speed, speed_std, ready, tk, pc):
    """:func:`planner_bound_nb` per fire: the bounds and which fires need the heading search."""
    best = np.empty(e.size)
    searched = np.zeros(e.size, dtype=np.bool_)
    for j in range(e.size):
        best[j], searched[j] = planner_bound_nb(e[j], n[j], speed[j], speed_std[j], ready[j], tk, pc)
    return best, searched


def tanker_rows(tankers) -> np.ndarray:
    """``(e, n, free_at, loads, heading, battery)`` rows of ``TankerInfo`` with a pose, for the kernels."""
    return np.array([(t.e_m, t.n_m, t.free_at_s, t.loads_left, t.heading_rad, t.battery_left_s) for t in tankers],
                    dtype=float).reshape(-1, 6)


def planner_service_bounds_fast(tankers, e_m, n_m, speed_m_s, speed_std_m_s, now_s, team: TeamModel,
                                pc: np.ndarray | None = None) -> np.ndarray:
    """:func:`planner_service_bounds`, compiled (same numbers, bit for bit; ``pc``: :func:`planner_constants`)."""
    # contiguous: the callers pass column views, and one layout means one compiled signature
    # (which the policy's load-time warm-up then covers)
    e_m, n_m = np.ascontiguousarray(e_m, dtype=float), np.ascontiguousarray(n_m, dtype=float)
    sp, sd = np.ascontiguousarray(speed_m_s, dtype=float), np.ascontiguousarray(speed_std_m_s, dtype=float)
    now = np.ascontiguousarray(now_s, dtype=float)
    pc = planner_constants(team) if pc is None else pc
    best, searched = _service_bounds_kernel(e_m, n_m, sp, sd, now, tanker_rows(tankers), pc)
    if searched.any():  # rare: a tanker close to the fire; the reference handles these fires
        js = np.flatnonzero(searched)
        best[js] = planner_service_bounds(tankers, e_m[js], n_m[js], sp[js], sd[js], now[js], team)
    return best
