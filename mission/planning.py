"""The scouts' bridge to ``planner``: which targets, which tankers, and the allocation call.

Targets: the fire the scout observed plus every other confirmed track within half a camera
footprint of it that no open task serves (the fires the scout can vouch for). Tankers: the free
ones with retardant left, as ``planner.TankerState`` at their current pose. The planner does
the rest (TEB, T_UB, zones, Dubins order, recruitment: ``planner.allocate``).
"""

from __future__ import annotations

import math

# L1_TURN_FACTOR and ROLL_REVERSAL_S live with the shared decision code (policy.dispatch).
from policy.dispatch import L1_TURN_FACTOR, ROLL_REVERSAL_S, handover_targets, planning_tanker

__all__ = ["PlannerBridge", "L1_TURN_FACTOR", "ROLL_REVERSAL_S", "pose_along_turn", "start_track", "start_pose",
           "ON_CIRCLE_TOL", "TRACK_MAX_ANGLE_DEG", "AUTO_MARGIN_S"]

#: On its loiter circle: within this share of the loiter radius of the circle ...
ON_CIRCLE_TOL = 0.1
#: ... and flying within this angle of the circle's tangent; "inbound": within this angle of
#: the bearing to the staging point.
TRACK_MAX_ANGLE_DEG = 20.0
#: Seconds of flight beyond the measured hand-over that an inbound tanker must still be outside
#: its loiter circle at dispatch (the autopilot turns onto the circle once inside
#: WP_LOITER_RAD; the hand-over took 0-1 s in the flown demo runs).
AUTO_MARGIN_S = 1.0


def start_track(e_m: float, n_m: float, ve_m_s: float, vn_m_s: float, centre_en, loiter_radius_m: float,
                handover_s: float) -> str | None:
    """How a tanker near its staging point flies until its mission starts, when that is what the
    planner's start pose (:func:`start_pose`) assumes: ``"circle"`` - on its loiter circle about
    ``centre_en`` (within ``ON_CIRCLE_TOL`` of the radius, moving along its tangent);
    ``"inbound"`` - on the GUIDED straight to the staging point, far enough out that the mission
    starts (after ``handover_s`` + ``AUTO_MARGIN_S``) before the autopilot turns onto the circle.
    None otherwise: the tanker is joining its circle (inside it after the inbound straight,
    banked, often against the loiter direction). From there the autopilot's first leg is not the
    model's: the three demo sorties that overran their T_UB (issue 14, flown) were dispatched
    179-414 m from the staging point, with the planner's start heading 18-99 degrees off."""
    de, dn = e_m - centre_en[0], n_m - centre_en[1]
    d = math.hypot(de, dn)
    v = math.hypot(ve_m_s, vn_m_s)
    if v < 1.0 or d < 1.0:
        return None
    angle_max = math.radians(TRACK_MAX_ANGLE_DEG)
    radial = (de * ve_m_s + dn * vn_m_s) / (d * v)  # cos of the angle between velocity and outward radius
    if abs(d - loiter_radius_m) <= ON_CIRCLE_TOL * loiter_radius_m and abs(radial) <= math.sin(angle_max):
        return "circle"
    if -radial >= math.cos(angle_max) and d >= loiter_radius_m + v * (max(handover_s, 0.0) + AUTO_MARGIN_S):
        return "inbound"
    return None


def start_pose(track: str, e_m: float, n_m: float, ve_m_s: float, vn_m_s: float, centre_en, dt_s: float):
    """Pose ``(e, n, compass heading)`` after ``dt_s`` of the flight :func:`start_track` named:
    on along the loiter circle (:func:`pose_along_turn`), or straight on when inbound."""
    if track == "circle":
        return pose_along_turn(e_m, n_m, ve_m_s, vn_m_s, centre_en, dt_s)
    return e_m + ve_m_s * dt_s, n_m + vn_m_s * dt_s, math.atan2(ve_m_s, vn_m_s) % (2 * math.pi)


def pose_along_turn(e_m: float, n_m: float, ve_m_s: float, vn_m_s: float, centre_en, dt_s: float):
    """Pose ``(e, n, compass heading)`` after ``dt_s`` on the circle about ``centre_en`` the
    vehicle is flying (direction from its velocity); straight on when it is not near a circle."""
    de, dn = e_m - centre_en[0], n_m - centre_en[1]
    r2 = de * de + dn * dn
    if r2 < 50.0 ** 2 or math.hypot(ve_m_s, vn_m_s) < 1.0:
        return e_m + ve_m_s * dt_s, n_m + vn_m_s * dt_s, math.atan2(ve_m_s, vn_m_s) % (2 * math.pi)
    omega = (de * vn_m_s - dn * ve_m_s) / r2  # rad/s, counter-clockwise positive (ENU)
    a = omega * dt_s
    c, s = math.cos(a), math.sin(a)
    pe, pn = centre_en[0] + c * de - s * dn, centre_en[1] + s * de + c * dn
    we, wn = c * ve_m_s - s * vn_m_s, s * ve_m_s + c * vn_m_s
    return pe, pn, math.atan2(we, wn) % (2 * math.pi)


class PlannerBridge:
    def __init__(self, scenario):
        import planner

        self._planner = planner
        self.sc = scenario
        self.config = planner.PlannerConfig.from_scenario(scenario)

    def _targets(self, track, tracker, busy: set[int]):
        return handover_targets(track, tracker.confirmed_tracks(), 0.5 * self.config.fov_width_m, busy)

    def _tanker_state(self, tankers, tid: int):
        """The tanker as the planner sees it. The bound must include the mission hand-over
        (upload and AUTO, measured on earlier sorties, in sim seconds) plus the roll reversal,
        with the pose moved on along the loiter circle for that time, and the autopilot's
        effective turn radius (``L1_TURN_FACTOR`` times the scenario's bank-limited radius; the
        vehicle's LIM_ROLL_CD is the scenario's bank_max_deg); the run-in is in
        ``PlannerConfig.run_in_m`` (from ``[tankers] run_in_m``, as ``drop_geometry.drop_run`` flies it)."""
        v = tankers.fleet.views[tid]
        tv = tankers.tankers[tid]
        left_s = self.sc.tankers.battery_s * max(v.battery_pct, 0.0) / 100.0 if v.battery_pct >= 0 else None
        # Where it will be when it starts to turn the planned way: on along its loiter circle
        # about the staging point, or straight on while inbound (``start_track``; a free tanker
        # is one of the two: ``TankerMachine.free``), for the hand-over and the roll reversal.
        handover_s = tankers.handover_estimate_s()
        lead_s = handover_s + ROLL_REVERSAL_S
        track = start_track(v.e_m, v.n_m, v.ve_m_s, v.vn_m_s, tv.staging_en, tankers.loiter_radius_m(), handover_s)
        e, n, h = start_pose(track or "circle", v.e_m, v.n_m, v.ve_m_s, v.vn_m_s, tv.staging_en, lead_s)
        return planning_tanker(self.sc, tid, (e, n), h, loads_remaining=tv.loads_left, battery_time_left_s=left_s,
                               available_at_s=tankers.fleet.t_s + lead_s)

    def plan(self, track, free_tankers: list[int], tracker, tankers):
        """``planner.Allocation`` (``tanker_id``, ``plan``), or None when nobody can serve.

        ``track``: the observed fire; ``tracker``: the team's ``estimators.FirespotTracker``;
        ``tankers``: the ``mission.tankers.TankerMachine`` (poses, loads, open tasks, hand-over)."""
        targets = self._targets(track, tracker, tankers.busy_track_ids())
        states = [self._tanker_state(tankers, tid) for tid in free_tankers]
        alloc = self._planner.allocate(targets, states, self.config, now_s=tankers.fleet.t_s, first_id=track.id)
        if alloc.tanker_id is None or alloc.plan is None:
            return None
        return alloc
