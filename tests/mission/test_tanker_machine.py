"""The tanker state machine under scripted MAVLink messages (no simulator, no socket).

Messages go through the fleet mirror's ``apply`` as the mission loop does; commands are read off
a recording actuator, task payloads off the bus. Positions and the release point are checked
against the scripted telemetry by hand (the retardant's fall integrated step by step).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scripted_messages import Bus, VehicleScript, bank_limited_radius_m, fallen_throw_m, on_loiter_circle

from contracts import topics
from contracts.scenario import load_scenario
from contracts.vehicle import MAV_CMD_DO_SET_SERVO, PlaneMode
from mission.actuator import RecordingActuator
from mission.drop_geometry import staging_point
from mission.stats import MissionStats
from mission.tankers import UPLOAD_TIMEOUT_S, TankerMachine
from mission.vehicle_state import HEARTBEAT_TIMEOUT_S, FleetState
from models.geo import LocalFrame
from planner.types import DropPoint, WaypointPlan

SC = load_scenario("test")
FRAME = LocalFrame.from_site(SC.site)
TID, OTHER = 2, 1


def plan_of(*points, t_ub_s=300.0) -> WaypointPlan:
    return WaypointPlan(points=tuple(points), t_ub_s=t_ub_s, guarantee=0.9, cut_reason=None,
                        order=tuple(range(len(points))), path_length_m=5000.0, tanker_id=TID)


def point(e, n, heading_deg, track_id=7):
    return DropPoint(e_m=e, n_m=n, track_ids=(track_id,), arrival_bound_s=200.0, teb=0.6,
                     heading_rad=math.radians(heading_deg))


class Rig:
    """A fleet mirror, the tanker machine, and the tanker's (and another vehicle's) messages."""

    def __init__(self, sc=SC):
        self.sc = sc
        self.fleet = FleetState(FRAME)
        self.act, self.bus, self.stats = RecordingActuator(), Bus(), MissionStats()
        self.machine = TankerMachine(sc, self.fleet, self.act, self.bus, self.stats)
        self.tanker = VehicleScript(TID, FRAME, tanker=True)
        self.other = VehicleScript(OTHER, FRAME, tanker=False)  # its messages advance the clock too
        self.staging = staging_point(sc, 0, 1)
        self.circle = on_loiter_circle(self.staging, sc.tankers)  # where it holds, flying east (clockwise)
        self.links: list[tuple] = []

    def feed(self, *msgs, sysid=TID):
        for m in msgs:
            assert self.fleet.apply(sysid, m) is not None
            self.links += self.fleet.link_changes()
            if sysid in self.machine:
                self.machine.step(sysid)

    def at_staging(self, t_s, mode=PlaneMode.GUIDED):
        self.feed(self.tanker.position(t_s, *self.circle, 120.0, ve_m_s=60.0), self.tanker.heartbeat(mode))

    def started(self):
        self.feed(self.tanker.heartbeat())  # a vehicle appears with its first HEARTBEAT
        self.at_staging(1.0)
        self.machine.start([TID])
        return self

    def tasks(self):
        return self.bus.on(topics.key_tasks(TID))


def test_start_stages_the_tanker_and_it_is_free_only_near_its_staging_point():
    rig = Rig().started()
    assert rig.act.take() == [("start_tanker", TID, 120.0), ("stage", TID, *rig.staging, 120.0)]
    assert rig.machine.free() == [TID]
    r = bank_limited_radius_m(SC.tankers)
    e, n = rig.staging
    rig.feed(rig.tanker.position(2.0, e + 1.9 * r, n, 120.0, ve_m_s=-60.0))  # on the straight in
    assert rig.machine.free() == [TID]
    rig.feed(rig.tanker.position(3.0, e + 2.1 * r, n, 120.0, ve_m_s=-60.0))
    assert rig.machine.free() == []


def test_a_tanker_joining_its_loiter_circle_is_not_free():
    """Free only in the two flights the planner's start pose models (``planning.start_track``):
    on the loiter circle along its tangent, or on the straight in, far enough out that the
    mission starts before the autopilot turns onto the circle; not inside the circle (the
    flown demo's three T_UB overruns were dispatched there) nor turning onto it."""
    from models.aircraft import holding_radius_m

    rig = Rig().started()
    e, n = rig.staging
    hold = holding_radius_m(SC.tankers.cruise_speed_m_s, SC.tankers.bank_max_deg)
    cases = [((e, n + hold), (60.0, 0.0), True),  # on the circle, clockwise
             ((e, n + hold), (-60.0, 0.0), True),  # on the circle, counter-clockwise
             ((e, n + hold), (0.0, -60.0), False),  # on it but flying across it (inwards)
             ((e + 0.5 * hold, n), (-60.0, 0.0), False),  # inside, on the way through the centre
             ((e, n), (60.0, 0.0), False),  # over the staging point
             ((e + hold + 60.0 * 2.5, n), (-60.0, 0.0), False),  # in, but 2.5 s out < hand-over (2 s) + 1 s
             ((e + hold + 60.0 * 3.5, n), (-60.0, 0.0), True),  # in, 3.5 s of flight from the circle
             ((e + hold + 60.0 * 3.5, n), (0.0, 60.0), False)]  # out there, but not flying in
    t = 2.0
    for (pe, pn), (ve, vn), free in cases:
        rig.feed(rig.tanker.position(t, pe, pn, 120.0, ve_m_s=ve, vn_m_s=vn), rig.tanker.heartbeat(PlaneMode.GUIDED))
        assert (rig.machine.free() == [TID]) is free, ((pe - e, pn - n), (ve, vn))
        t += 1.0


def test_sortie_uploaded_flying_two_drops_done_and_staged_again():
    rig = Rig().started()
    rig.act.take()
    rig.feed(rig.tanker.item_reached(40))  # left over from an earlier mission: must never count as a drop
    p1, p2 = point(100.0, 120.0, 90.0), point(200.0, 60.0, 180.0, track_id=8)
    rig.at_staging(20.0)
    task = rig.machine.assign(TID, plan_of(p1, p2), scout=OTHER)
    rig.machine.publish_task(task)
    ((cmd, sysid, items),) = rig.act.take()
    assert (cmd, sysid) == ("fly_mission", TID)
    servo = [it.seq for it in items if it.command == MAV_CMD_DO_SET_SERVO]
    assert task.releases == servo and len(servo) == 2
    assert (task.status, task.track_ids, task.dispatched_t) == ("uploaded", (7, 8), 20.0)
    assert rig.machine.free() == [] and rig.machine.busy_track_ids() == {7, 8}
    assert rig.stats.sorties == 1

    rig.feed(rig.tanker.heartbeat(PlaneMode.AUTO), rig.tanker.mission_current(1))
    assert task.status == "uploaded"  # AUTO, but the upload's MISSION_ACK was not seen
    rig.feed(rig.tanker.position(23.5, *rig.circle, 120.0, ve_m_s=60.0), rig.tanker.mission_ack())
    assert task.status == "flying" and task.flying_t == 23.5 and task.drops_done == 0
    assert rig.machine.handover_estimate_s() == pytest.approx(3.5)

    # first release: the last report is 0.4 s short of the release line, 3 m left of it, at 60 m/s east
    throw = fallen_throw_m(60.0, 120.0)
    line_e, line_n = p1.e_m - throw, p1.n_m
    rig.feed(rig.tanker.position(100.0, line_e - 24.0, line_n + 3.0, 120.0, ve_m_s=60.0),
             rig.tanker.mission_current(servo[0] + 1))
    assert task.status == "drop" and task.drops_done == 1 and task.last_drop_t == 100.0
    drop = rig.tasks()[-1]
    assert drop["status"] == "drop" and drop["drops_done"] == 1
    assert (drop["release_e_m"], drop["release_n_m"]) == (pytest.approx(line_e, abs=0.2), pytest.approx(line_n + 3.0,
                                                                                                       abs=0.05))
    assert drop["release_t_s"] == pytest.approx(100.4, abs=0.01)
    assert (drop["footprint_e_m"], drop["footprint_n_m"]) == (pytest.approx(p1.e_m, abs=0.2),
                                                              pytest.approx(p1.n_m + 3.0, abs=0.05))
    assert drop["footprint_heading_deg"] == pytest.approx(90.0)
    assert (drop["drop_e_m"], drop["drop_n_m"]) == (pytest.approx(line_e - 24.0, abs=0.05),
                                                    pytest.approx(line_n + 3.0, abs=0.05))
    assert rig.machine.tankers[TID].loads_left == SC.tankers.capacity_drops - 1

    # second release: heading south, reported by MISSION_ITEM_REACHED of the servo item itself
    rig.feed(rig.tanker.mission_current(servo[1] - 1),
             rig.tanker.position(140.0, p2.e_m, p2.n_m + throw + 30.0, 120.0, vn_m_s=-60.0))
    assert task.drops_done == 1
    rig.feed(rig.tanker.position(140.5, p2.e_m, p2.n_m + throw, 120.0, vn_m_s=-60.0),
             rig.tanker.item_reached(servo[1]))
    assert task.status == "done" and task.drops_done == 2 and task.done_t == 140.5
    drop, done = rig.tasks()[-2:]
    assert done["status"] == "done" and done["service_time_s"] == pytest.approx(140.5 - 20.0)
    assert (drop["footprint_e_m"], drop["footprint_n_m"]) == (pytest.approx(p2.e_m, abs=0.05),
                                                              pytest.approx(p2.n_m, abs=0.2))
    assert drop["footprint_heading_deg"] == pytest.approx(180.0)
    assert rig.act.take() == [("stage", TID, *rig.staging, 120.0)]  # loads left: back to staging
    assert [t["status"] for t in rig.tasks()] == ["uploaded", "flying", "drop", "drop", "done"]
    assert rig.stats.drops == 2 and len(rig.machine.drop_log) == 2
    rig.at_staging(200.0)
    assert rig.machine.free() == [TID] and rig.machine.busy_track_ids() == set()


def test_an_empty_tanker_reloads_on_its_statustext_then_is_staged():
    sc = dataclasses.replace(SC, tankers=dataclasses.replace(SC.tankers, capacity_drops=1))
    rig = Rig(sc).started()
    rig.act.take()
    rig.feed(rig.tanker.statustext("Reloaded"))  # before this sortie: does not count
    task = rig.machine.assign(TID, plan_of(point(100.0, 120.0, 90.0), point(200.0, 60.0, 0.0)), scout=OTHER)
    ((_, _, items),) = rig.act.take()
    assert len(task.points) == 1 and len(task.releases) == 1  # one load: the first point only
    rig.feed(rig.tanker.mission_ack(), rig.tanker.heartbeat(PlaneMode.AUTO), rig.tanker.mission_current(1))
    rig.feed(rig.tanker.position(90.0, 0.0, 120.0, 120.0, ve_m_s=60.0), rig.tanker.mission_current(len(items)))
    assert task.status == "done"
    tv = rig.machine.tankers[TID]
    assert tv.loads_left == 0 and tv.reloading_since == 90.0
    assert rig.act.take() == []  # not staged: its mission is over, the autopilot flies RTL to reload
    rig.feed(rig.tanker.heartbeat(PlaneMode.RTL), rig.tanker.position(150.0, sc.site.airbase_e_m,
                                                                      sc.site.airbase_n_m, 0.0))
    rig.at_staging(151.0, mode=PlaneMode.RTL)
    assert rig.machine.free() == [] and tv.loads_left == 0  # the old "Reloaded" was before the drop
    rig.feed(rig.tanker.statustext("Tanker 2: Reloaded at airbase"), rig.tanker.heartbeat(PlaneMode.RTL))
    assert tv.loads_left == 1 and tv.reloading_since is None
    assert rig.act.take() == [("stage", TID, *rig.staging, sc.tankers.altitude_m)]
    rig.at_staging(400.0)
    assert rig.machine.free() == [TID]


def test_a_sortie_that_never_starts_or_leaves_auto_is_aborted():
    rig = Rig().started()
    rig.act.take()
    task = rig.machine.assign(TID, plan_of(point(100.0, 120.0, 90.0)), scout=OTHER)
    rig.at_staging(1.0 + UPLOAD_TIMEOUT_S)
    assert task.status == "uploaded"
    rig.at_staging(1.5 + UPLOAD_TIMEOUT_S)
    assert task.status == "aborted" and rig.tasks()[-1]["status"] == "aborted"
    assert "service_time_s" not in rig.tasks()[-1]
    assert [c[0] for c in rig.act.take()] == ["fly_mission", "stage"]

    task = rig.machine.assign(TID, plan_of(point(100.0, 120.0, 90.0)), scout=OTHER)
    rig.feed(rig.tanker.mission_ack(), rig.tanker.heartbeat(PlaneMode.AUTO), rig.tanker.mission_current(1))
    assert task.status == "flying"
    rig.feed(rig.tanker.heartbeat(PlaneMode.GUIDED))  # someone took it out of AUTO before the drop
    assert task.status == "aborted" and task.drops_done == 0
    assert rig.machine.tankers[TID].loads_left == SC.tankers.capacity_drops
    assert [c[0] for c in rig.act.take()] == ["fly_mission", "stage"]


def test_a_lost_tanker_is_not_free_until_its_heartbeat_is_back():
    rig = Rig().started()
    for t in np.arange(2.0, 12.0, 1.0):  # only the other vehicle is heard: the fleet clock runs on
        rig.feed(rig.other.heartbeat(), rig.other.position(t, 0.0, 0.0, 40.0), sysid=OTHER)
    assert rig.links == [(TID, "lost", 1.0)]
    assert rig.fleet.lost == {TID: pytest.approx(1.0 + HEARTBEAT_TIMEOUT_S + 1.0)}
    assert rig.fleet.views[TID].link_ok is False
    assert rig.machine.free() == []  # still at its staging point, but nothing can count on it
    rig.at_staging(12.0)
    assert rig.links[-1] == (TID, "back", pytest.approx(7.0))
    assert rig.machine.free() == [TID]
