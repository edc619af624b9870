"""Lost vehicles (issue 15 item 3) under scripted MAVLink: detection, hand-over, re-planning, back.

Two scouts (sysids 1, 2) and two tankers (3, 4) of the ``test`` scenario (counts raised) send
scripted dialect messages through the mission loop; the policy always explores, the planner is a
stand-in that answers each dispatch with one drop point and records which tankers it was offered,
and commands are read off a recording actuator. Failures are what a vehicle would send:
HEARTBEAT system_status, SYS_STATUS sensor health, BATTERY_STATUS charge state, STATUSTEXT.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scripted_messages import Bus, RecordingPlanner, VehicleScript, on_loiter_circle

from contracts import topics
from contracts.dialect import mavlink
from contracts.scenario import load_scenario
from contracts.vehicle import CopterMode, PlaneMode
from mission.actuator import RecordingActuator
from mission.drop_geometry import staging_point
from mission.explore_legs import SweepPlan
from mission.mission_loop import MissionLoop
from mission.tankers import TANKER_HOME_BATTERY_PCT
from mission.vehicle_state import FAILURE_TEXT_HOLD_S, HEARTBEAT_TIMEOUT_S, FleetState
from models.geo import LocalFrame
from policy.coverage import coverage_path

SC = load_scenario("test", **{"scouts.count": 2, "tankers.count": 2})
FRAME = LocalFrame.from_site(SC.site)
ALT = SC.scouts.altitude_m
S1, S2, T1, T2 = 1, 2, 3, 4
FIRE = np.array([120.0, 80.0, 1.0, 2.0, 0.5])  # [qe, qn, R, U, theta]


def heartbeat(script: VehicleScript, status=mavlink.MAV_STATE_ACTIVE, armed=True, mode=None):
    kind = mavlink.MAV_TYPE_FIXED_WING if script.tanker else mavlink.MAV_TYPE_QUADROTOR
    mode = (PlaneMode.GUIDED if script.tanker else CopterMode.GUIDED) if mode is None else mode
    return script._wire(script._mav.heartbeat_encode(kind, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                     1 | (128 if armed else 0), mode, status))


_ALL = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | 1


def sys_status(script: VehicleScript, health=_ALL, remaining=80):
    return script._wire(script._mav.sys_status_encode(_ALL, _ALL, health, 200, 15000, 100, remaining,
                                                      0, 0, 0, 0, 0, 0))


def battery_status(script: VehicleScript, charge_state, remaining=50):
    return script._wire(script._mav.battery_status_encode(0, 0, 0, 2000, [65535] * 10, -1, -1, -1, remaining,
                                                          0, charge_state))


class ExplorePolicy:
    name = "explore"

    def __init__(self):
        self.seen = []

    def act(self, inp, rng):
        self.seen.append(inp)
        return 0


class Team:
    """The loop and four scripted vehicles; ``tick`` is one sim second of their messages."""

    def __init__(self, during_service=None):
        self.policy, self.planner = ExplorePolicy(), RecordingPlanner(200.0)
        self.act, self.bus = RecordingActuator(), Bus()
        self.loop = MissionLoop(SC, self.policy, self.act, self.bus, seed=0, planner=self.planner,
                                during_service=during_service)
        self.v = {S1: VehicleScript(S1, FRAME, False), S2: VehicleScript(S2, FRAME, False),
                  T1: VehicleScript(T1, FRAME, True), T2: VehicleScript(T2, FRAME, True)}
        self.at = {S1: (10.0, 10.0, 0.0), S2: (280.0, 280.0, 0.0),
                   T1: (*on_loiter_circle(staging_point(SC, 0, 2), SC.tankers), 120.0),
                   T2: (*on_loiter_circle(staging_point(SC, 1, 2), SC.tankers), 120.0)}
        self.silent: set[int] = set()
        self.status = {sid: mavlink.MAV_STATE_ACTIVE for sid in self.v}
        self.mode = {T1: PlaneMode.GUIDED, T2: PlaneMode.GUIDED}
        self.t = 0.0

    def feed(self, sysid, *msgs):
        for m in msgs:
            self.loop.feed(sysid, m)

    def tick(self, sees=()):
        self.t += 1.0
        for sid, script in self.v.items():
            if sid in self.silent:
                continue
            ve = 60.0 if script.tanker else 0.0
            self.feed(sid, script.position(self.t, *self.at[sid], ve_m_s=ve))
            if sid in sees:
                self.feed(sid, script.fire_detection(self.t, self.at[sid], FIRE))
            self.feed(sid, heartbeat(script, self.status[sid], mode=self.mode.get(sid)))

    def start(self):
        for sid, script in self.v.items():
            self.feed(sid, heartbeat(script))
        self.tick()
        assert self.loop.started
        self.at[S1], self.at[S2] = (10.0, 10.0, ALT), (280.0, 280.0, ALT)
        self.tick()
        assert {self.loop.scouts.tasks[s].phase for s in (S1, S2)} == {"explore"}

    def links(self):
        return self.bus.on(topics.KEY_LINK)

    def decisions(self, stage=None):
        return [d for d in self.bus.on(topics.KEY_DECISION) if stage is None or d["stage"] == stage]

    def scout_over_fire_confirms(self, sid):
        self.at[sid] = (FIRE[0], FIRE[1], ALT)
        for _ in range(5):
            self.tick(sees={sid})
        (track,) = self.loop.tracker.confirmed_tracks()
        return track


# ---------------------------------------------------------------------------- detection


@pytest.mark.parametrize("failure, reason", [
    (lambda s: heartbeat(s, mavlink.MAV_STATE_EMERGENCY), "system_status EMERGENCY"),
    (lambda s: heartbeat(s, mavlink.MAV_STATE_CRITICAL), "system_status CRITICAL"),
    (lambda s: sys_status(s, health=_ALL & ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY), "battery failed"),
    (lambda s: sys_status(s, health=_ALL & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS), "motor failed"),
    (lambda s: battery_status(s, mavlink.MAV_BATTERY_CHARGE_STATE_FAILED), "battery failed"),
    (lambda s: s.statustext("Motor failure: no thrust", mavlink.MAV_SEVERITY_ALERT),
     "statustext: Motor failure: no thrust"),
    (lambda s: heartbeat(s, armed=False), "disarmed in flight"),
])
def test_a_reported_failure_makes_a_vehicle_lost_and_its_end_brings_it_back(failure, reason):
    fleet = FleetState(FRAME)
    tk, other = VehicleScript(T1, FRAME, True), VehicleScript(S1, FRAME, False)
    for sid, s in ((T1, tk), (S1, other)):
        fleet.apply(sid, heartbeat(s))
        fleet.apply(sid, sys_status(s))
    fleet.expect_airborne.add(T1)
    assert fleet.link_changes() == [] and fleet.available(T1)
    fleet.apply(T1, tk.position(3.0, 0.0, 0.0, 120.0))
    fleet.apply(T1, failure(tk))
    assert fleet.link_changes() == [(T1, "lost", 3.0)] and fleet.lost_reason[T1] == reason
    assert not fleet.available(T1) and fleet.views[T1].link_ok  # failed, not silent
    # healthy again (the text counts for FAILURE_TEXT_HOLD_S), the other vehicle's clock runs on
    t = 4.0 + (FAILURE_TEXT_HOLD_S if "statustext" in reason else 0.0)
    fleet.apply(S1, other.position(t, 0.0, 0.0, 0.0))
    fleet.apply(S1, heartbeat(other))
    for msg in (heartbeat(tk), sys_status(tk), battery_status(tk, mavlink.MAV_BATTERY_CHARGE_STATE_OK)):
        fleet.apply(T1, msg)
    assert fleet.link_changes() == [(T1, "back", 3.0)] and fleet.available(T1)


def test_a_failsafe_text_or_a_scout_on_the_ground_before_take_off_is_no_loss():
    fleet = FleetState(FRAME)
    tk, sc = VehicleScript(T1, FRAME, True), VehicleScript(S1, FRAME, False)
    fleet.apply(T1, heartbeat(tk))
    fleet.apply(S1, heartbeat(sc, armed=False))  # not expected airborne yet
    fleet.apply(T1, tk.statustext("Fuel failsafe: RTL", mavlink.MAV_SEVERITY_CRITICAL))
    fleet.apply(T1, tk.statustext("Motor failure", mavlink.MAV_SEVERITY_WARNING))  # not critical
    assert fleet.link_changes() == []


def test_a_gap_in_what_the_ground_station_received_does_not_make_the_fleet_lost():
    fleet = FleetState(FRAME)
    a, b = VehicleScript(T1, FRAME, True), VehicleScript(S1, FRAME, False)
    for t in (0.0, 1.0, 2.0):
        for sid, s in ((T1, a), (S1, b)):
            fleet.apply(sid, s.position(t, 0.0, 0.0, 50.0))
            fleet.apply(sid, heartbeat(s))
            assert fleet.link_changes() == []
    fleet.apply(T1, a.position(10.0, 0.0, 0.0, 50.0))  # nothing from anyone for 8 s: our receiver stalled
    assert fleet.link_changes() == [] and fleet.receive_gaps == [(10.0, 8.0)]
    for t in np.arange(10.25, 20.0, 0.25):  # then only T1 talks: S1 is lost one timeout after the gap
        fleet.apply(T1, a.position(float(t), 0.0, 0.0, 50.0))
        fleet.apply(T1, heartbeat(a))
        changes = fleet.link_changes()
        if changes:
            assert changes == [(S1, "lost", 10.0)] and t == pytest.approx(10.0 + HEARTBEAT_TIMEOUT_S + 0.25)
    assert fleet.lost_reason == {S1: "no heartbeat"}


# ---------------------------------------------------------------------------- scouts


def test_a_lost_scouts_fire_goes_to_the_other_scout_and_its_chunk_is_swept_by_it():
    m = Team()
    m.start()
    track = m.scout_over_fire_confirms(S1)
    found_t = m.t
    assert m.loop.scouts.found_by[track.id] == S1
    # S1 reaches its leg's end over the fire, exploits it (the policy explores: force the hand-over
    # path instead) - put S1 into observing the fire as an exploit would
    st = m.loop.scouts.tasks[S1]
    st.phase, st.track_id, st.since_t, st.target_en = "observe", track.id, m.t, (FIRE[0], FIRE[1])
    m.status[S1] = mavlink.MAV_STATE_EMERGENCY  # motor out: it still talks, and says so
    m.tick()
    lost = [e for e in m.links() if e["status"] == "lost"]
    assert [(e["sysid"], e["reason"]) for e in lost] == [(S1, "system_status EMERGENCY")]
    assert m.loop.scouts.active == [S2] and st.phase == "lost"
    assert m.loop.tracker.track(track.id) is not None  # the track is kept
    assert m.loop.scouts.found_by[track.id] == S2  # its fires count as the other scout's
    assert set(m.loop.scouts.looking_poses()) == {S2}
    # one chunk now: the whole pattern, S2 starting at the cell nearest to it
    sweep = m.loop.scouts.sweep
    path = coverage_path(SC.mission.exploration_pattern, SC.map.width_cells, SC.map.height_cells, SC.scouts.fov_cells)
    assert len(sweep.chunks) == 1 and np.array_equal(sweep.chunks[0].cells, path)
    cell_xy = (path[sweep.cursor[0]] + 0.5) * SC.map.cell_size_m
    all_xy = (path + 0.5) * SC.map.cell_size_m
    assert math.dist(cell_xy, (280.0, 280.0)) == pytest.approx(np.hypot(*(all_xy - 280.0).T).min())
    assert not sweep.all_covered_since(found_t)  # a partial first lap is not coverage
    # S2's next decision is the hand-over: it flies to the fire, observes it, dispatches a tanker
    m.at[S2] = (*m.loop.scouts.tasks[S2].target_en, ALT)
    m.tick()
    (ho,) = m.decisions("handover")
    assert (ho["scout"], ho["track_id"]) == (S2, track.id) and m.loop.scouts.tasks[S2].phase == "travel"
    assert m.loop.stats.reassignments == 1
    m.at[S2] = (FIRE[0], FIRE[1], ALT)
    for _ in range(int(SC.scouts.observe_time_s) + 2):
        m.tick(sees={S2})
    assert m.planner.requests and m.planner.requests[0][0] == track.id
    assert m.loop.tasks[0].scout == S2
    assert m.policy.seen and all(len(inp.scouts_e_n) == 1 for inp in m.policy.seen[2:])


def test_a_silent_scout_is_not_looking_and_its_misses_do_not_kill_a_track():
    m = Team()
    m.start()
    track = m.scout_over_fire_confirms(S1)
    m.silent.add(S1)  # link cut over the fire: no more detections from there
    for k in range(30):
        m.tick()
        if k >= 2:  # its last position report is over 2 s old
            assert S1 not in m.loop.scouts.looking_poses()
    assert m.loop.tracker.track(track.id) is not None
    assert [e["reason"] for e in m.links()] == ["no heartbeat"]


# ---------------------------------------------------------------------------- tankers


def _dispatched(m):
    track = m.scout_over_fire_confirms(S1)
    st = m.loop.scouts.tasks[S1]
    st.phase, st.track_id, st.since_t, st.target_en = "observe", track.id, m.t, (FIRE[0], FIRE[1])
    for _ in range(int(SC.scouts.observe_time_s) + 1):
        m.tick(sees={S1})
    (task,) = m.loop.tasks
    # held: it watches the sortie; free (the default): it explores at once
    assert st.phase == ("watch" if m.loop.scouts.during_service == "hold" else "explore")
    assert task.status == "uploaded"
    return track, task


@pytest.mark.parametrize("during_service", ["hold", "explore"])
def test_a_lost_tankers_unfinished_drops_are_re_planned_with_the_other_tanker(during_service):
    """Held, the watching scout dispatches again at once; free, nobody watches the fire: it is
    handed over, and the next scout to decide flies to it, observes it and dispatches."""
    m = Team(during_service)
    m.start()
    track, task = _dispatched(m)
    first = task.tanker
    other = T2 if first == T1 else T1
    m.feed(first, m.v[first].mission_ack())
    m.mode[first] = PlaneMode.AUTO
    m.tick(sees={S1})
    m.feed(first, m.v[first].mission_current(1))
    assert task.status == "flying"
    m.silent.add(first)  # its link is cut mid-sortie
    for _ in range(7):
        m.tick(sees={S1})
    assert [(e["sysid"], e["status"]) for e in m.links()] == [(first, "lost")]
    assert task.status == "aborted"
    aborted = m.bus.on(topics.key_tasks(first))[-1]
    assert aborted["reason"].startswith("tanker lost") and aborted["reopened_track_ids"] == [track.id]
    if during_service == "explore":
        assert m.loop.scouts.handover == [track.id] and len(m.planner.requests) == 1
        m.loop.scouts.tasks[S1].deadline_t = m.t  # its explore leg ends: it decides, takes the fire
        m.tick(sees={S1})
        (handover,) = m.decisions("handover")
        assert (handover["scout"], handover["track_id"]) == (S1, track.id) and not m.loop.scouts.handover
        for _ in range(int(SC.scouts.observe_time_s) + 2):  # over it already: observe, then dispatch
            m.tick(sees={S1})
    else:
        m.tick(sees={S1})  # the watching scout dispatches again at once, to the tanker that is left
    assert m.planner.requests[-1] == (track.id, [other])
    assert [t.tanker for t in m.loop.tasks] == [first, other] and m.loop.tasks[1].is_open
    assert m.loop.stats.reassignments == 1
    # the first tanker is back: staged again, with the unreleased drop taken off its loads
    m.silent.discard(first)
    m.mode[first] = PlaneMode.GUIDED
    m.act.take()
    m.tick(sees={S1})
    assert m.links()[-1]["status"] == "back"
    assert [c[:2] for c in m.act.take() if c[0] == "stage"] == [("stage", first)]
    assert m.loop.tankers.tankers[first].loads_left == SC.tankers.capacity_drops - len(task.releases)
    assert first in m.loop.tankers.free()


def test_a_tanker_low_on_battery_goes_home_gets_no_task_and_rejoins_when_reloaded():
    m = Team()
    m.start()
    m.feed(T1, sys_status(m.v[T1], remaining=int(TANKER_HOME_BATTERY_PCT) - 1))
    m.act.take()
    m.tick()
    (home,) = [c for c in m.act.take() if c[0] == "fly_mission"]
    assert home[1] == T1
    lat, lon, _ = FRAME.to_latlon(SC.site.airbase_e_m, SC.site.airbase_n_m)
    assert (home[2][-1].x, home[2][-1].y) == (round(lat * 1e7), round(lon * 1e7))
    assert T1 not in m.loop.tankers.free() and T2 in m.loop.tankers.free()
    assert m.loop.stats.sent_home == 1
    m.feed(T1, sys_status(m.v[T1], remaining=100), m.v[T1].statustext("Reloaded 4 loads, refuelled"))
    m.tick()
    assert [c[:2] for c in m.act.take() if c[0] == "stage"] == [("stage", T1)]
    assert T1 in m.loop.tankers.free()


def test_resplit_covers_every_cell_once_among_the_scouts_left():
    plan = SweepPlan.from_scenario(SC, 3)
    new = plan.resplit(SC, [(0.0, 0.0), (300.0, 300.0)], t_s=50.0)
    cells = np.vstack([c.cells for c in new.chunks])
    path = coverage_path(SC.mission.exploration_pattern, SC.map.width_cells, SC.map.height_cells, SC.scouts.fov_cells)
    assert np.array_equal(cells, path)
    assert new.cursor[0] == 0 and new.loop_start_t[0] == 50.0
    assert new.cursor[1] > 0 and new.loop_start_t[1] == -math.inf
