"""Scout and tanker decision code shared by the learning environment and the ground station.

One decision flow (issue 14): ``policy.discrete_event.FirefightCore`` and the ground station
(``mission.scouts`` / ``mission.planning.PlannerBridge``) both call these functions, so the
policy learns on the decisions that fly:

* :func:`known_fire` and :func:`speed_std_from_cov`: one observation row per track, with the
  speed uncertainty taken from the track's velocity covariance (the ground station used to
  pass a constant 0.1 m/s);
* :func:`handover_targets`: which fires a dispatch covers (the observed fire plus every other
  known fire within half a camera footprint that no open task serves);
* :func:`planning_tanker`: the tanker as the planner sees it (the autopilot's effective turn
  radius, ``L1_TURN_FACTOR`` times the bank-limited one);
* :func:`dispatch`: ``planner.allocate`` (greedy by availability, recruitment, and through it
  ``planner.build_waypoint_list``: TEB, Steiner zones, multi-point lists, Case 3, escape time,
  battery, retardant, turn radius and run-in);
* :data:`DURING_SERVICE` / :data:`DEFAULT_DURING_SERVICE`: what the scout does once it has handed
  its fire over (``EnvConfig.during_service``, ``--during-service`` of ``policy.train``,
  ``policy.evaluate`` and ``mission.ground_station``).

Dependency rule: planner <- policy <- mission; nothing here imports ``mission``.
"""

from __future__ import annotations

import math

import numpy as np

import planner
from models.aircraft import holding_radius_m, turn_radius_m

from .encoding import KnownFire

__all__ = ["L1_TURN_FACTOR", "ROLL_REVERSAL_S", "DURING_SERVICE", "DEFAULT_DURING_SERVICE",
           "check_during_service", "speed_std_from_cov", "known_fire", "handover_targets",
           "planning_tanker", "dispatch", "staging_point",
           "max_tanker_wait_s"]

#: The tanker's L1 guidance (L1 ~ 700 m) flies a big turn wider than the bank-limited radius
#: R = v^2 / (g tan(bank_max)): it holds the full bank only while the L1 point is > 53 degrees
#: off the nose and then converges onto the leg from where the mission started. Measured in SITL
#: (demo, 20x, turns of 130-200 degrees onto the run-in): 450-950 m more than the Dubins path with
#: R, i.e. a Dubins radius of ~1.4 R. The planner's legs use R_eff = 1.4 R so that T_UB covers
#: the flown path; the vehicle itself banks to the scenario's bank_max_deg (LIM_ROLL_CD).
L1_TURN_FACTOR = 1.4
#: Seconds a tanker flies on along its loiter circle after the hand-over before it turns the
#: planned way: rolling from the loiter bank into the opposite bank took ~4-6 s (SITL, demo).
ROLL_REVERSAL_S = 4.0
#: The scout once it has handed its fire over to a tanker. "explore": it is free at once (paper
#: Sec. V-B: it explores while the tanker serves; its next decision is made at the hand-over).
#: "hold" (the ablation; the v1 environment and the ground station before issue 14): it stays
#: over the fire while the tanker serves - the environment until the plan's T_UB, the ground
#: station until the sortie is over (at most its T_UB plus a margin) - and observes it once more.
DURING_SERVICE = ("explore", "hold")
#: The one default of the environment (``EnvConfig``), the training/evaluation CLIs and the
#: ground station.
DEFAULT_DURING_SERVICE = "explore"


def check_during_service(mode: str) -> str:
    """``mode`` if it is one of :data:`DURING_SERVICE`, else a ``ValueError`` naming them."""
    if mode not in DURING_SERVICE:
        raise ValueError(f"during_service = {mode!r} must be one of {', '.join(map(repr, DURING_SERVICE))}")
    return mode


def speed_std_from_cov(velocity_cov) -> float:
    """The speed's std the policy sees: ``sqrt(lambda_max(P_vv))`` (the planner's
    ``LinearGaussianTarget.speed_quantile`` uses the same eigenvalue); 0 for a bad matrix."""
    p = np.asarray(velocity_cov, dtype=float)
    if p.shape != (2, 2) or not np.all(np.isfinite(p)):
        return 0.0
    lam = float(np.linalg.eigvalsh(0.5 * (p + p.T))[-1])
    return math.sqrt(lam) if lam > 0.0 else 0.0


def known_fire(track_id: int, e_m: float, n_m: float, ve_m_s: float, vn_m_s: float, intensity_kw_m: float,
               pos_std_m: float, speed_std_m_s: float, *, exploited_count: int = 0, being_serviced: bool = False,
               found_by: int = -1) -> KnownFire:
    """One row of the policy's observation (the same builder in the env and the ground station)."""
    return KnownFire(track_id=int(track_id), e_m=float(e_m), n_m=float(n_m), intensity_kw_m=float(intensity_kw_m),
                     pos_std_m=float(pos_std_m), exploited_count=int(exploited_count),
                     being_serviced=bool(being_serviced), found_by=int(found_by),
                     speed_m_s=float(math.hypot(ve_m_s, vn_m_s)), speed_std_m_s=float(speed_std_m_s))


def handover_targets(first, candidates, radius_m: float, busy: set[int]) -> list:
    """``first`` plus every candidate within ``radius_m`` of it that is not ``busy`` (by ``.id``).

    Objects need ``id`` and ``position_m`` (planner targets: estimator tracks or
    ``planner.LinearGaussianTarget``)."""
    out = [first]
    p0 = np.asarray(first.position_m, dtype=float)
    for tr in candidates:
        if tr.id == first.id or tr.id in busy:
            continue
        if math.hypot(*(np.asarray(tr.position_m, dtype=float) - p0)) <= radius_m:
            out.append(tr)
    return out


def planning_tanker(scenario, tanker_id: int, position_m, heading_rad: float, *, loads_remaining: int,
                    battery_time_left_s: float | None, available_at_s: float) -> planner.TankerState:
    """``planner.TankerState`` with the autopilot's effective turn radius (``L1_TURN_FACTOR``)."""
    return planner.TankerState.from_scenario(
        scenario, id=tanker_id, position_m=position_m, heading_rad=heading_rad, loads_remaining=loads_remaining,
        battery_time_left_s=battery_time_left_s, available_at_s=available_at_s, turn_factor=L1_TURN_FACTOR)


def dispatch(first, candidates, tankers: list, config: planner.PlannerConfig, now_s: float,
             busy: set[int]) -> planner.Allocation | None:
    """The exploit hand-over: targets around ``first``, then ``planner.allocate``; None = nobody can serve."""
    targets = handover_targets(first, candidates, 0.5 * config.fov_width_m, busy)
    alloc = planner.allocate(targets, tankers, config, now_s=now_s, first_id=first.id)
    if alloc.tanker_id is None or alloc.plan is None:
        return None
    return alloc


def staging_point(scenario, k: int, n: int) -> tuple[float, float]:
    """Where idle tanker ``k`` of ``n`` loiters: towards the airbase, far enough out that a drop
    run's straight run-in (``drop_run``) lies on the way in, so the flown path is about as long
    as the planner's (tankers spread 20 degrees apart): beyond half the map diagonal from the
    map centre by the run-in, the loiter radius the tanker circles on (WP_LOITER_RAD as the
    SITL sets it: ``models.aircraft.holding_radius_m``) and two turn radii, so that from anywhere
    on its loiter circle the tanker can turn towards the fire and meet the run-in's start on the
    straight (the autopilot flies direct to a waypoint; it cannot fly a tight Dubins turn
    onto the line just before it)."""
    w, h = scenario.map.width_m, scenario.map.height_m
    ce, cn = w / 2, h / 2
    be, bn = scenario.site.airbase_e_m - ce, scenario.site.airbase_n_m - cn
    base = math.atan2(be, bn) if math.hypot(be, bn) > 1.0 else math.radians(225.0)
    ang = base + math.radians(20.0) * (k - (n - 1) / 2)
    tks = scenario.tankers
    hold = holding_radius_m(tks.cruise_speed_m_s, tks.bank_max_deg)
    dist = tks.run_in_m + hold + 2.0 * turn_radius_m(tks.cruise_speed_m_s, tks.bank_max_deg) + 0.5 * math.hypot(w, h)
    return ce + dist * math.sin(ang), cn + dist * math.cos(ang)


def max_tanker_wait_s(scenario) -> float:
    """How long an observing scout waits for a tanker to get back to staging before it decides
    again: two observations, or twice nine bank-limited turn radii at cruise."""
    tk = scenario.tankers
    r = turn_radius_m(tk.cruise_speed_m_s, tk.bank_max_deg)
    return max(2 * scenario.scouts.observe_time_s, 2.0 * 9.0 * r / tk.cruise_speed_m_s)
