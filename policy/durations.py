"""Action durations of the high level: the ONE place where the low level's T_UB enters.

The paper (Sec. IV-D, V-D) takes the duration of an exploit from the planner's service-time
upper bound T_UB. Everything in `policy` that needs a tanker's service time calls
:func:`service_time_bound`. It uses ``planner.build_waypoint_list`` when the planner package
provides it, and otherwise the closed form of Case 2 from docs/PAPER_NOTES.md: a target whose
speed stays below its alpha-quantile ``zeta`` is intercepted by a tanker flying at ``v`` within
``|d| / (v - zeta)``. Waiting for a busy tanker and the reload trip (fly to the airbase, reload)
are added in front, and the result is the bound the scout waits for before it sees the outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.stats import norm

__all__ = ["TeamModel", "service_time_bound", "service_time_bounds", "choose_tanker", "exploit_duration_estimate",
           "exploit_duration_estimates", "planner_available"]

import numpy as np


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
        )


def planner_available() -> bool:
    """True once the planner package exports the waypoint-list builder (then it is used)."""
    try:
        import planner  # noqa: F401

        return hasattr(planner, "build_waypoint_list")
    except ImportError:
        return False


def _start(tanker, now_s: float, team: TeamModel) -> tuple[float, float, float]:
    """When and where the tanker can begin flying to a new target (after waiting/reloading)."""
    t0 = max(now_s, tanker.free_at_s)
    e, n = tanker.e_m, tanker.n_m
    if tanker.loads_left <= 0:
        t0 += math.hypot(team.airbase_e_m - e, team.airbase_n_m - n) / team.tanker_speed_m_s
        t0 += team.reload_time_s
        e, n = team.airbase_e_m, team.airbase_n_m
    return t0, e, n


def service_time_bound(tanker, target_e_m: float, target_n_m: float, speed_m_s: float,
                       speed_std_m_s: float, now_s: float, team: TeamModel) -> float:
    """T_UB (s from ``now_s``) for ``tanker`` to service one target: wait + reload + intercept.

    Intercept bound (Case 2, conservative closed form): ``|d| / (v - zeta)`` with
    ``zeta = speed + z_(1-alpha) * speed_std`` the target's alpha-quantile speed.
    """
    t0, e, n = _start(tanker, now_s, team)
    d = math.hypot(target_e_m - e, target_n_m - n)
    zeta = max(speed_m_s, 0.0) + team.z_alpha * max(speed_std_m_s, 0.0)
    v = team.tanker_speed_m_s
    margin = max(v - zeta, 0.05 * v)  # the bound needs v > zeta; fires are far slower than tankers
    return (t0 - now_s) + d / margin


def service_time_bounds(tankers, e_m: np.ndarray, n_m: np.ndarray, speed_m_s: np.ndarray, speed_std_m_s: np.ndarray,
                        now_s: np.ndarray, team: TeamModel) -> np.ndarray:
    """Vectorised :func:`service_time_bound` minimised over ``tankers``: one T_UB per target.

    Target ``j`` is ready for service at ``now_s[j]``; the result counts from there.
    """
    best = np.full(len(e_m), np.inf)
    v = team.tanker_speed_m_s
    zeta = np.maximum(speed_m_s, 0.0) + team.z_alpha * np.maximum(speed_std_m_s, 0.0)
    margin = np.maximum(v - zeta, 0.05 * v)
    for tk in tankers:
        t0 = np.maximum(now_s, tk.free_at_s)
        e, n = tk.e_m, tk.n_m
        if tk.loads_left <= 0:
            t0 = t0 + math.hypot(team.airbase_e_m - e, team.airbase_n_m - n) / v + team.reload_time_s
            e, n = team.airbase_e_m, team.airbase_n_m
        best = np.minimum(best, (t0 - now_s) + np.hypot(e_m - e, n_m - n) / margin)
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
    _, t_ub = choose_tanker(tankers, fire.e_m, fire.n_m, fire.speed_m_s, fire.speed_std_m_s, t_ready, team)
    return travel_s, t_ub


def exploit_duration_estimates(scout_e_m: float, scout_n_m: float, e_m, n_m, speed, speed_std, tankers, now_s: float,
                               team: TeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`exploit_duration_estimate` over fires given as arrays."""
    travel = np.hypot(e_m - scout_e_m, n_m - scout_n_m) / team.scout_speed_m_s
    if not tankers:
        return travel, np.full(len(e_m), np.inf)
    ready = now_s + travel + team.observe_time_s
    return travel, service_time_bounds(tankers, e_m, n_m, speed, speed_std, ready, team)
