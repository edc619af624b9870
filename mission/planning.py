"""The core's bridge to ``planner``: which targets, which tankers, and the allocation call.

Targets: the fire the scout observed plus every other confirmed track within half a camera
footprint of it that no open task serves (the fires the scout can vouch for). Tankers: the free
ones with retardant left, as ``planner.TankerState`` at their current pose. The planner does
the rest (TEB, T_UB, zones, Dubins order, recruitment: ``planner.allocate``).
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["PlannerBridge", "TURN_RADIUS_FACTOR"]

#: The SITL tanker's autopilot banks at most LIM_ROLL_CD = 35 deg while the scenario's bank_max_deg
#: is 40 deg: R = v^2 / (g tan(bank)) is tan(40)/tan(35) = 1.2 times larger in flight. (A larger,
#: "L1 inefficiency" factor of 1.8 moved the planned headings and made drops and bounds worse.)
TURN_RADIUS_FACTOR = 1.2


class PlannerBridge:
    def __init__(self, scenario):
        import planner

        self._planner = planner
        self.sc = scenario
        self.config = planner.PlannerConfig.from_scenario(scenario)

    def _targets(self, core, track):
        busy = {tid for t in core.tasks if t.status not in ("done", "aborted") for tid in t.track_ids}
        radius = 0.5 * self.config.fov_width_m
        out = [track]
        for tr in core.tracker.confirmed_tracks():
            if tr.id == track.id or tr.id in busy:
                continue
            if math.hypot(*(tr.position_m - track.position_m)) <= radius:
                out.append(tr)
        return out

    def _tanker_state(self, core, tid: int):
        """The tanker as the planner sees it. Two things the bound must include: the mission
        hand-over (upload and AUTO, measured on earlier sorties, in sim seconds) and the turn
        radius the autopilot really flies (``TURN_RADIUS_FACTOR``)."""
        v = core.views[tid]
        tv = core.tankers[tid]
        left_s = self.sc.tankers.battery_s * max(v.battery_pct, 0.0) / 100.0 if v.battery_pct >= 0 else None
        st = self._planner.TankerState.from_scenario(
            self.sc, id=tid, position_m=(v.e_m, v.n_m), heading_rad=math.radians(v.heading_deg),
            loads_remaining=tv.loads_left, battery_time_left_s=left_s,
            available_at_s=core.t_s + core.handover_estimate_s())
        return dataclasses.replace(st, min_turn_radius_m=st.min_turn_radius_m * TURN_RADIUS_FACTOR,
                                   omega_max_rad_s=st.omega_max_rad_s / TURN_RADIUS_FACTOR)

    def plan(self, core, track, free_tankers: list[int]):
        """``planner.Allocation`` (``tanker_id``, ``plan``), or None when nobody can serve."""
        targets = self._targets(core, track)
        tankers = [self._tanker_state(core, tid) for tid in free_tankers]
        alloc = self._planner.allocate(targets, tankers, self.config, now_s=core.t_s, first_id=track.id)
        if alloc.tanker_id is None or alloc.plan is None:
            return None
        return alloc
