"""The scout state machine under scripted MAVLink messages, wired by the mission loop.

One scout (sysid 1) and one tanker (sysid 2) of the ``test`` scenario send scripted messages
(HEARTBEAT, GLOBAL_POSITION_INT, FIRE_DETECTION, MISSION_ACK, MISSION_CURRENT); the loop folds
them into its mirrors and the real tracker. The policy is scripted (it returns the choices the
test gives it and keeps the observations), the planner is a stand-in that records each dispatch
request and answers with one drop point, and the commands are read off a recording actuator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scripted_messages import Bus, RecordingPlanner, VehicleScript, bank_limited_radius_m, on_loiter_circle

from contracts import topics
from contracts.scenario import load_scenario
from contracts.vehicle import PlaneMode
from mission.actuator import RecordingActuator
from mission.drop_geometry import staging_point
from mission.explore_legs import SweepPlan
from mission.mission_loop import MissionLoop
from mission.vehicle_state import HEARTBEAT_TIMEOUT_S
from models.geo import LocalFrame

SC = load_scenario("test")
FRAME = LocalFrame.from_site(SC.site)
SID, TID = 1, 2
ALT = SC.scouts.altitude_m
FIRE = np.array([120.0, 80.0, 1.0, 2.0, 0.5])  # [qe, qn, R, U, theta] of the one fire
T_UB = 250.0


class ScriptedPolicy:
    name = "scripted"

    def __init__(self, choices):
        self.choices = list(choices)
        self.seen = []

    def act(self, inp, rng):
        self.seen.append(inp)
        return self.choices.pop(0)


class Mission:
    """The loop and the two vehicles' scripts; ``tick`` is one sim second of their messages."""

    def __init__(self, choices, during_service=None):
        self.policy, self.planner = ScriptedPolicy(choices), RecordingPlanner(T_UB)
        self.act, self.bus = RecordingActuator(), Bus()
        self.loop = MissionLoop(SC, self.policy, self.act, self.bus, seed=0, planner=self.planner,
                                during_service=during_service)
        self.scout, self.tanker = VehicleScript(SID, FRAME, tanker=False), VehicleScript(TID, FRAME, tanker=True)
        self.staging = staging_point(SC, 0, 1)
        self.scout_at, self.t = (FIRE[0], FIRE[1], 0.0), 0.0

    def feed(self, sysid, *msgs):
        for m in msgs:
            self.loop.feed(sysid, m)

    def tick(self, scout_at=None, sees_fire=False, scout=True, tanker=True, tanker_mode=PlaneMode.GUIDED):
        self.t += 1.0
        if scout_at is not None:
            self.scout_at = scout_at
        if scout:
            self.feed(SID, self.scout.position(self.t, *self.scout_at))
            if sees_fire:
                self.feed(SID, self.scout.fire_detection(self.t, self.scout_at, FIRE))
            self.feed(SID, self.scout.heartbeat())
        if tanker:
            on_circle = on_loiter_circle(self.staging, SC.tankers)  # flying east: clockwise on it
            self.feed(TID, self.tanker.position(self.t, *on_circle, 120.0, ve_m_s=60.0),
                      self.tanker.heartbeat(tanker_mode))

    def decisions(self, stage=None):
        return [d for d in self.bus.on(topics.KEY_DECISION) if stage is None or d["stage"] == stage]

    def scout_task(self):
        return self.loop.scouts.tasks[SID]

    def start_and_take_off(self):
        """Both vehicles heard on the ground, the loop starts them; the scout climbs to altitude."""
        self.feed(SID, self.scout.heartbeat())
        self.feed(TID, self.tanker.heartbeat())
        self.tick()
        assert self.loop.started
        assert self.act.take() == [("start_scout", SID, ALT), ("start_tanker", TID, SC.tankers.altitude_m),
                                   ("stage", TID, *self.staging, SC.tankers.altitude_m)]
        assert self.scout_task().phase == "takeoff"
        self.tick(scout_at=(FIRE[0], FIRE[1], ALT), sees_fire=True)  # at altitude: the first choice


def test_scout_explores_exploits_observes_dispatches_watches_and_decides_again():
    """``during_service="hold"`` (the ablation): the scout watches the sortie and revisits."""
    m = Mission(choices=[0, 1, 0], during_service="hold")
    m.start_and_take_off()

    # explore: the next leg of its sweep chunk, from where it is
    (explore,) = m.decisions()
    leg = SweepPlan.from_scenario(SC, 1).next_leg(0, (FIRE[0], FIRE[1]), t_s=m.t)
    assert explore["action"] == "explore" and explore["scout"] == SID and explore["stage"] == "choose"
    assert m.scout_task().phase == "explore"
    ((cmd, sysid, e, n, alt),) = m.act.take()
    assert (cmd, sysid, alt) == ("goto", SID, ALT) and (e, n) == pytest.approx(leg, abs=1e-9)
    assert not m.policy.seen[0].fires  # nothing confirmed yet

    # it keeps seeing the fire on its way; the tracker confirms it (3 detections)
    for _ in range(5):
        m.tick(sees_fire=True)
    (track,) = m.loop.tracker.confirmed_tracks()
    assert track.position_m == pytest.approx(FIRE[:2], abs=0.5)
    assert m.bus.on(topics.KEY_TRACKS)
    assert m.scout_task().phase == "explore" and len(m.decisions()) == 1

    # the leg's end reached: the policy sees the fire (found by this scout) and exploits it
    m.tick(scout_at=(*leg, ALT))
    inp = m.policy.seen[1]
    assert [f.track_id for f in inp.fires] == [track.id] and inp.fires[0].found_by == 0
    assert inp.tankers[0].loads_left == SC.tankers.capacity_drops
    exploit = m.decisions()[-1]
    assert (exploit["action"], exploit["track_id"], exploit["stage"]) == ("exploit", track.id, "choose")
    assert m.scout_task().phase == "travel" and m.scout_task().track_id == track.id
    ((cmd, _, e, n, _),) = m.act.take()
    assert cmd == "goto" and (e, n) == pytest.approx(tuple(track.position_m))

    # over the fire: observe for observe_time_s, following the estimate, then ask for a tanker
    m.tick(scout_at=(FIRE[0], FIRE[1], ALT), sees_fire=True)
    assert m.scout_task().phase == "observe"
    t_obs = m.t
    while m.t < t_obs + SC.scouts.observe_time_s - 1:
        m.tick(sees_fire=True)
        assert m.scout_task().phase == "observe" and not m.planner.requests
    m.tick(sees_fire=True)
    assert m.planner.requests == [(track.id, [TID])]
    (dispatch,) = m.decisions("dispatch")
    assert (dispatch["tanker"], dispatch["n_points"], dispatch["t_ub_s"]) == (TID, 1, T_UB)
    assert dispatch["t"] == t_obs + SC.scouts.observe_time_s
    fly = [c for c in m.act.take() if c[0] == "fly_mission"]
    assert [c[1] for c in fly] == [TID]
    task = m.loop.tasks[0]
    assert (task.scout, task.track_ids, task.status) == (SID, (track.id,), "uploaded")
    assert m.bus.on(topics.key_tasks(TID))[-1]["status"] == "uploaded"

    # the scout watches until the task is over; its deadline is the T_UB, a margin and one loiter lap
    st = m.scout_task()
    r = bank_limited_radius_m(SC.tankers)
    assert st.phase == "watch" and st.task_id == task.task_id
    assert st.deadline_t == pytest.approx(dispatch["t"] + T_UB + 60.0 + 2 * math.pi * r / SC.tankers.cruise_speed_m_s)
    m.feed(TID, m.tanker.mission_ack())
    m.tick(sees_fire=True, tanker_mode=PlaneMode.AUTO)
    m.feed(TID, m.tanker.mission_current(1))
    assert task.status == "flying"
    m.tick(sees_fire=True, tanker_mode=PlaneMode.AUTO)
    m.feed(TID, m.tanker.mission_current(task.releases[0] + 1))
    assert task.status == "done" and m.scout_task().phase == "watch"
    m.tick(sees_fire=True)
    assert m.scout_task().phase == "revisit"

    # revisit: observe once more, then idle: the policy is asked again and explores
    t_rev = m.t
    while m.t < t_rev + SC.scouts.observe_time_s:
        assert len(m.policy.seen) == 2
        m.tick(sees_fire=True)
    assert len(m.policy.seen) == 3
    again = m.policy.seen[2].fires[0]
    assert again.exploited_count == 1 and not again.being_serviced
    assert m.policy.seen[2].tankers[0].loads_left == SC.tankers.capacity_drops - 1
    assert m.decisions()[-1]["action"] == "explore" and m.scout_task().phase == "explore"
    assert m.loop.stats.decisions == 3 and m.loop.stats.exploit == 1 and m.loop.stats.sorties == 1


def _exploit_and_observe(m):
    """Explore (nothing known), see the fire on the way, exploit it at the leg's end, observe it;
    returns the track and the tick at which the observation ends (the dispatch)."""
    m.start_and_take_off()
    for _ in range(5):
        m.tick(sees_fire=True)
    (track,) = m.loop.tracker.confirmed_tracks()
    m.tick(scout_at=(*m.scout_task().target_en, ALT))
    assert m.scout_task().phase == "travel"
    m.tick(scout_at=(FIRE[0], FIRE[1], ALT), sees_fire=True)
    assert m.scout_task().phase == "observe"
    t_obs = m.t
    while m.t < t_obs + SC.scouts.observe_time_s:
        m.tick(sees_fire=True)
    return track, t_obs + SC.scouts.observe_time_s


@pytest.mark.parametrize("during_service", [None, "explore"])
def test_by_default_the_scout_is_free_at_the_hand_over_and_explores_while_the_tanker_serves(during_service):
    """``during_service`` "explore" (the default, as the learning environment's: paper Sec. V-B):
    the policy is asked again in the same message as the dispatch, sees the fire being served,
    and the scout flies its next sweep leg; the sortie ends without it."""
    from policy.discrete_event import EnvConfig
    from policy.dispatch import DEFAULT_DURING_SERVICE

    assert DEFAULT_DURING_SERVICE == EnvConfig().during_service == "explore"
    m = Mission(choices=[0, 1, 0], during_service=during_service)
    assert m.loop.scouts.during_service == "explore"
    track, t_dispatch = _exploit_and_observe(m)
    (dispatch,) = m.decisions("dispatch")
    assert dispatch["t"] == t_dispatch and dispatch["tanker"] == TID
    choose = m.decisions("choose")
    assert len(choose) == 3 and choose[-1]["t"] == t_dispatch and choose[-1]["action"] == "explore"
    assert len(m.policy.seen) == 3
    seen = m.policy.seen[2].fires[0]
    assert seen.track_id == track.id and seen.being_serviced and seen.exploited_count == 1
    st = m.scout_task()
    assert st.phase == "explore" and st.task_id is None and st.track_id is None
    leg = [c for c in m.act.take() if c[0] == "goto"][-1]
    assert leg[1] == SID and (leg[2], leg[3]) == pytest.approx(st.target_en)
    assert math.hypot(leg[2] - FIRE[0], leg[3] - FIRE[1]) > m.loop.scouts.reach_m  # away from the fire
    # the tanker flies the sortie; the scout is not waiting for it
    task = m.loop.tasks[0]
    m.feed(TID, m.tanker.mission_ack())
    m.tick(tanker_mode=PlaneMode.AUTO)
    m.feed(TID, m.tanker.mission_current(1))
    m.tick(tanker_mode=PlaneMode.AUTO)
    m.feed(TID, m.tanker.mission_current(task.releases[0] + 1))
    assert task.status == "done" and m.scout_task().phase == "explore"
    assert m.loop.stats.decisions == 3 and m.loop.stats.sorties == 1


def test_an_unknown_during_service_is_a_clear_error():
    with pytest.raises(ValueError, match="'explore', 'hold'"):
        Mission(choices=[], during_service="loiter")


def test_a_scout_whose_heartbeat_is_lost_gets_no_task_while_lost_and_carries_on_when_back():
    m = Mission(choices=[0, 0])
    m.start_and_take_off()
    leg = m.scout_task().target_en
    m.act.take()
    last_heard = m.t
    for _ in range(12):  # its radio is out; the tanker's messages keep the loop going
        m.tick(scout=False)
    (lost,) = m.bus.on(topics.KEY_LINK)
    assert (lost["sysid"], lost["kind"], lost["status"]) == (SID, "scout", "lost")
    assert lost["since_t"] == last_heard
    assert HEARTBEAT_TIMEOUT_S < lost["t"] - last_heard <= HEARTBEAT_TIMEOUT_S + 1.0
    assert m.loop.fleet.lost == {SID: lost["t"]}
    assert len(m.decisions()) == 1 and not [c for c in m.act.take() if c[1] == SID]
    assert m.scout_task().phase == "lost" and lost["reason"] == "no heartbeat"
    assert m.loop.scouts.looking_poses() == {}  # no misses from where it was last heard

    m.feed(SID, m.scout.position(m.t, *leg, ALT))
    m.feed(SID, m.scout.heartbeat())  # back, airborne: taken in again and it decides at once
    back = m.bus.on(topics.KEY_LINK)[-1]
    assert (back["status"], back["since_t"]) == ("back", lost["t"])
    assert m.loop.fleet.lost == {} and m.loop.fleet.views[SID].link_ok
    assert len(m.decisions()) == 2 and m.act.take()[0][:2] == ("goto", SID)
    assert m.scout_task().phase == "explore" and m.loop.stats.vehicles_back == 1


def test_a_lost_tanker_gets_no_task_the_scout_waits_for_it():
    m = Mission(choices=[1], during_service="hold")
    m.start_and_take_off()
    for _ in range(3):  # explore was not chosen: there is no fire yet, option 0 is all there is
        m.tick(sees_fire=True)
    assert m.decisions()[0]["action"] == "explore"
    m.policy.choices = [1, 0]
    leg = m.scout_task().target_en
    for _ in range(int(HEARTBEAT_TIMEOUT_S) + 2):  # the tanker's radio is out
        m.tick(sees_fire=True, tanker=False)
    assert [p["status"] for p in m.bus.on(topics.KEY_LINK)] == ["lost"]
    assert m.scout_task().phase == "explore" and len(m.decisions()) == 1
    m.tick(scout_at=(*leg, ALT), tanker=False)
    inp = m.policy.seen[-1]
    assert inp.fires and inp.tankers[0].loads_left == 0  # the policy cannot count on a lost tanker
    m.tick(scout_at=(FIRE[0], FIRE[1], ALT), sees_fire=True, tanker=False)
    t_obs = m.t
    while m.t < t_obs + SC.scouts.observe_time_s:
        m.tick(sees_fire=True, tanker=False)
    assert m.scout_task().phase == "wait_tanker"  # no free tanker: it waits over the fire
    assert not m.planner.requests and not [c for c in m.act.take() if c[0] == "fly_mission"]

    m.tick(sees_fire=True)  # the tanker is back at its staging point (after the scout's messages)
    assert m.bus.on(topics.KEY_LINK)[-1]["status"] == "back" and not m.planner.requests
    m.tick(sees_fire=True)  # the scout's next message: it dispatches the tanker
    assert len(m.planner.requests) == 1 and m.planner.requests[0][1] == [TID]
    assert [c[1] for c in m.act.take() if c[0] == "fly_mission"] == [TID]
    assert m.scout_task().phase == "watch"


def test_a_sortie_whose_fire_is_seen_to_go_out_is_ended_before_its_drop_and_keeps_its_load():
    """The scout looks where the fire burned and sees nothing: the tracker removes the track on
    misses, and the tanker flying to it is sent back to staging without dropping (its load kept);
    the task ends "aborted" (no drop made) with reason "targets out"."""
    m = Mission(choices=[0, 1, 0])
    track, _ = _exploit_and_observe(m)
    task = m.loop.tasks[0]
    m.feed(TID, m.tanker.mission_ack())
    m.tick(tanker_mode=PlaneMode.AUTO)
    m.feed(TID, m.tanker.mission_current(1))
    assert task.status == "flying" and not m.loop.believed_out(track.id)
    m.act.take()
    for _ in range(10):  # over the fire, nothing seen: it is out
        m.tick(scout_at=(FIRE[0], FIRE[1], ALT), tanker_mode=PlaneMode.AUTO)
        if m.loop.tracker.track(track.id) is None:
            break
    assert m.loop.tracker.track(track.id) is None and m.loop.believed_out(track.id)
    m.tick(tanker_mode=PlaneMode.AUTO)  # the tanker's next message: its sortie ends
    assert (task.status, task.drops_done) == ("aborted", 0)
    last = m.bus.on(topics.key_tasks(TID))[-1]
    assert (last["status"], last["reason"]) == ("aborted", "targets out")
    assert [c[:2] for c in m.act.take() if c[0] == "stage"] == [("stage", TID)]
    assert m.loop.tankers.tankers[TID].loads_left == SC.tankers.capacity_drops
    assert m.loop.stats.drops_skipped == 1 and m.loop.stats.drops == 0
    # a track merged into another (the fire burns on under another id) is not "out"
    assert not m.loop.believed_out(track.id + 1000)
