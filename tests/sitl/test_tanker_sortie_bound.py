"""T_UB against flown JSBSim sorties from every state a tanker coming back to its staging point
passes through (the demo's C130 and autopilot; the ground station's planner inputs and mission).

A tanker flies back in GUIDED (the straight in, the loiter entry, the circle). At a dispatch
time the test builds the planner's tanker as ``mission.planning.PlannerBridge`` does (pose
after the hand-over + ``ROLL_REVERSAL_S`` by ``start_pose``, ``policy.dispatch.planning_tanker``),
plans one drop on a fixed fire with ``planner.allocate``, uploads ``drop_geometry.sortie_mission``
after the hand-over, switches to AUTO and flies until the release waypoint is reached: the
service time the summary scores (dispatch -> release) must be within the plan's T_UB wherever
``start_track`` lets the ground station dispatch. The states it does not (joining the circle)
are where the old rule - free anywhere within two turn radii, pose along a circle about the
staging point at the current distance - put the flown demo's three overruns (issue 14):
the slow sweep shows the same overruns here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from tanker_approach import approach

import planner
from contracts.scenario import load_scenario
from contracts.vehicle import MavResult, PlaneMode
from mission.drop_geometry import sortie_mission
from mission.planning import ROLL_REVERSAL_S, pose_along_turn, start_pose, start_track
from models.geo import LocalFrame
from policy.dispatch import planning_tanker
from sitl.vehicles import TankerVehicle

pytest.importorskip("jsbsim")

HANDOVER_S = 0.5  # the flown demo's median hand-over (upload + AUTO) was 0.25-0.5 s
DT_S = 0.25
BEARING_DEG = 66.0  # the tanker comes back from the map side (east-north-east of its staging point)
FIRE_EN = (300.0, 300.0)  # the demo map's centre


def _sortie(t_dispatch_s: float, rule: str = "new"):
    """``(start_track, service_s, t_ub_s)`` of a sortie dispatched at ``t_dispatch_s``, or None
    when the rule does not count the tanker as free then."""
    sc = load_scenario("demo")
    tk = sc.tankers
    staging, hold, near, start, heading_deg = approach(sc, BEARING_DEG)
    v = TankerVehicle(4, sc, (*start, tk.altitude_m), heading_deg=heading_deg)
    assert v.set_mode(PlaneMode.GUIDED) == MavResult.ACCEPTED
    assert v.goto(*staging, tk.altitude_m) == MavResult.ACCEPTED
    t = 0.0

    def step():
        nonlocal t
        t += DT_S
        v.step_to(t)

    while t < t_dispatch_s - 1e-9:
        step()
    (e, n, _), (ve, vn, _) = v.position_enu_m, v.velocity_enu_m_s
    if math.hypot(e - staging[0], n - staging[1]) > near:
        return None
    track = start_track(e, n, ve, vn, staging, hold, HANDOVER_S)
    lead = HANDOVER_S + ROLL_REVERSAL_S
    if rule == "new":
        if track is None:
            return None
        pe, pn, ph = start_pose(track, e, n, ve, vn, staging, lead)
    else:  # before issue 14's fix
        pe, pn, ph = pose_along_turn(e, n, ve, vn, staging, lead)
    state = planning_tanker(sc, 4, (pe, pn), ph, loads_remaining=tk.capacity_drops, battery_time_left_s=None,
                            available_at_s=t + lead)
    fire = planner.LinearGaussianTarget(1, FIRE_EN, (0.0, 0.0), np.eye(2) * 4.0, np.eye(2) * 1e-4,
                                        scout_altitude_m=sc.scouts.altitude_m)
    plan = planner.allocate([fire], [state], planner.PlannerConfig.from_scenario(sc), now_s=t, first_id=1).plan
    assert plan is not None and plan.points
    sortie = sortie_mission(LocalFrame.from_site(sc.site), sc, (e, n, math.atan2(ve, vn)), list(plan.points)[:1])
    t0 = t
    while t < t0 + HANDOVER_S - 1e-9:
        step()
    v.set_mission(sortie.items)
    assert v.set_mode(PlaneMode.AUTO) == MavResult.ACCEPTED
    v.pop_events()
    release_wp = sortie.releases[0] - 1  # the release waypoint; its DO_SET_SERVO follows it
    while t < t0 + 300.0:
        step()
        if any(ev.kind == "item_reached" and ev.seq >= release_wp for ev in v.pop_events()):
            return track, t - t0, plan.t_ub_s
    raise AssertionError("the release waypoint was not reached")


@pytest.mark.parametrize("t_dispatch_s, track", [(29.0, "inbound"), (182.0, "circle")])
def test_sortie_within_t_ub_from_the_straight_in_and_with_the_fire_behind_on_the_circle(t_dispatch_s, track):
    """Short: dispatched on the straight in (a 165-degree turn), and on the loiter circle with
    the fire right behind (a 176-degree turn against the circle's direction)."""
    got = _sortie(t_dispatch_s)
    assert got is not None and got[0] == track
    _, service_s, t_ub_s = got
    assert service_s <= t_ub_s, (service_s, t_ub_s)


@pytest.mark.slow
def test_sortie_within_t_ub_from_every_state_the_ground_station_dispatches_in():
    """Every 4 s of the way back and ~1.5 laps of the loiter circle: within T_UB whenever the
    tanker is free; the old rule overran in the loiter entry the new one leaves out."""
    judged = 0
    for t_d in np.arange(26.0, 200.0, 4.0):
        got = _sortie(float(t_d))
        if got is None:
            continue
        judged += 1
        assert got[2] >= got[1], (t_d, got)
    assert judged >= 25  # the straight in and the circle (28 of the 44 times)
    over = [(t_d, got) for t_d in np.arange(32.0, 58.0, 4.0) if (got := _sortie(float(t_d), rule="old"))
            and got[0] is None and got[1] > got[2]]
    assert len(over) >= 2, over
