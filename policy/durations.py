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
The tanker's choice is the planner's greedy rule (smallest bound). Scout travel is straight
flight at cruise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from planner.bounds import case2_bounds

__all__ = ["TeamModel", "service_time_bound", "service_time_bounds", "case2_one_point_bounds", "choose_tanker",
           "exploit_duration_estimate", "exploit_duration_estimates"]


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
