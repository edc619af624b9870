"""The mission loop: the paper's hierarchy driven by MAVLink telemetry, on sim time.

:class:`MissionCore` is fed the vehicles' MAVLink messages one by one, in arrival order
(:meth:`feed`), and answers with commands through an :class:`Actuator` and with payloads
(tracks, decisions, tasks) through a sink. It keeps its own view of every vehicle, updated only
from those messages, and it never receives ground truth: the referee's channel reaches the
recorder and the scorer, not this class. Given the same message sequence, scenario, policy and
seed it makes the same decisions (tests replay a recorded run through a fresh core to show it).

Per scout: take-off -> idle -> (explore: fly the next leg of its sweep chunk | exploit: fly to
the fire, observe ``observe_time_s``, ask the planner for a tanker and a waypoint list under
TEB/T_UB, hand it to the tanker, hover and watch until the task is done, observe again
(the revisit), idle). Each idle moment asks the policy (the same ``policy.encoding`` observation
as the learning environment). Per tanker: free -> task (mission upload with drop items, AUTO)
-> drops -> done -> free; a tanker with no loads left leaves the pool.

Deviations from the paper (also in docs/GROUND_STATION.md):
* the observation time before planning is the scenario's ``observe_time_s`` (the paper leaves it
  implicit: the perception agent must estimate the target before the action agent is sent);
* the scout waits over the fire until the tanker's task ends (or its T_UB, plus a margin, runs
  out) and observes once more before its next decision: the paper's action duration for an
  exploit is the T_UB; here it is what the tanker actually needed, measured;
* misses: every ``window_s`` of sim time each scout's footprint without a detection counts a
  miss for the tracks under it (the estimator then removes fires that went out).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from contracts import topics
from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE, CopterMode, MissionItem, PlaneMode
from estimators import Detection, FirespotTracker
from models.aircraft import drop_footprint, holding_radius_m, retardant_throw_m, turn_radius_m
from models.geo import LocalFrame

from .link import VehicleProxy
from .sweep import SweepPlan

__all__ = ["CORE_TYPES", "Actuator", "MissionCore", "ScoutTask", "TankerTask", "detection_from_message",
           "mission_items", "drop_run"]

#: The messages the core reads; it ignores every other type (ATTITUDE, VFR_HUD, GPS_RAW_INT ...
#: are half the traffic), so the ground station does not even queue them for it.
#: Sim seconds without a HEARTBEAT (vehicles send 1 Hz) before the core counts a vehicle as lost.
HEARTBEAT_TIMEOUT_S = 5.0
CORE_TYPES = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS", "MISSION_CURRENT",
                        "MISSION_ITEM_REACHED", "MISSION_ACK", "EXTENDED_SYS_STATE", "STATUSTEXT", "FIRE_DETECTION"})

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_SET_SERVO = 183
FRAME_REL_ALT_INT = 6


class Actuator(Protocol):
    """Where the core's commands go (the live link, or a recorder of intents in a replay)."""

    def start_scout(self, sysid: int, alt_m: float) -> None: ...
    def start_tanker(self, sysid: int, alt_m: float) -> None: ...
    def stage(self, sysid: int, e_m: float, n_m: float, alt_m: float) -> None: ...
    def goto(self, sysid: int, e_m: float, n_m: float, alt_m: float) -> None: ...
    def fly_mission(self, sysid: int, items: list[MissionItem]) -> None: ...
    def hold(self, sysid: int, kind: str) -> None: ...


def detection_from_message(msg) -> Detection:
    """A FIRE_DETECTION message as the estimator's Detection (sim time from ``time_usec``)."""
    return Detection(
        t_s=msg.time_usec * 1e-6, scout_sysid=int(msg.scout_sysid), scout_e_m=msg.scout_e_m,
        scout_n_m=msg.scout_n_m, scout_u_m=msg.scout_u_m, phi_x_rad=msg.phi_x_rad, phi_y_rad=msg.phi_y_rad,
        r_meas=msg.r_meas, u_meas=msg.u_meas, theta_meas_rad=msg.theta_meas_rad,
        intensity_kw_m=msg.intensity_kw_m, angle_std_rad=msg.angle_std_rad, r_std=msg.r_std,
        u_std=msg.u_std, theta_std_rad=msg.theta_std_rad,
    )


def drop_run(start_pose, points, run_in_m: float, lead_m: float, entry_fracs: tuple = (1.0, 3.5 / 6.0, 1.5 / 6.0)):
    """Waypoints (e, n) for the planner's drop points, and per point the index of its release
    waypoint. Each run is a straight line along the planned heading through entry waypoints
    ``entry_fracs * run_in_m`` before the aim point (the first is where the planner's run-in
    starts: ``[tankers] run_in_m``, the same length ``planner.PlannerConfig.run_in_m`` counts),
    ending at the release point ``lead_m`` before the aim (the retardant flies on). Entries
    that would not lie before the release are left out. The autopilot's L1 guidance turns onto
    the line at the first entry point and is aligned by the release: a sampled Dubins path from
    a pose that is already stale when the mission starts put drops 20-180 m off the line.

    Waypoints along the planned Dubins turn (every <= 90 degrees of arc, or only its end) made
    the flown path longer, not shorter (SITL, demo): the L1 guidance corners at each one. The
    planner instead assumes the autopilot's wider effective turn (``mission.planning``)."""
    del start_pose  # the line is fixed by the plan; kept for callers' symmetry
    wps, release_idx = [], []
    for p in points:
        h = float(getattr(p, "heading_rad", 0.0))
        ue, un = math.sin(h), math.cos(h)
        for f in entry_fracs:
            back = f * run_in_m
            if back > lead_m + 1.0:
                wps.append((p.e_m - back * ue, p.n_m - back * un))
        wps.append((p.e_m - lead_m * ue, p.n_m - lead_m * un))
        release_idx.append(len(wps) - 1)
    return wps, release_idx


def mission_items(frame: LocalFrame, home_en: tuple[float, float], wps, release_idx, alt_m: float,
                  end_en: tuple[float, float] | None) -> tuple[list[MissionItem], list[int]]:
    """A tanker mission: item 0 home, the waypoints, a DO_SET_SERVO release after each release
    waypoint (whose acceptance radius is small, so the leg's finish line triggers it exactly),
    optionally a last waypoint. Returns the items and the seq of each release item."""
    def wp(e, n, radius_m=0.0):
        lat, lon, _ = frame.to_latlon(e, n)
        return dict(command=MAV_CMD_NAV_WAYPOINT, frame=FRAME_REL_ALT_INT, x=int(round(lat * 1e7)),
                    y=int(round(lon * 1e7)), z=float(alt_m), param2=float(radius_m))

    raw = [dict(wp(*home_en), frame=0, z=0.0)]
    releases = []
    rel = set(release_idx)
    for k, (e, n) in enumerate(wps):
        raw.append(wp(e, n, 3.0 if k in rel else 0.0))
        if k in rel:
            releases.append(len(raw))
            raw.append(dict(command=MAV_CMD_DO_SET_SERVO, frame=2, param1=float(DROP_SERVO_CHANNEL),
                            param2=float(DROP_SERVO_PWM_RELEASE)))
    if end_en is not None:
        raw.append(wp(*end_en))
    items = [MissionItem(seq=k, current=1 if k == 1 else 0, **d) for k, d in enumerate(raw)]
    return items, releases


@dataclass
class TankerTask:
    task_id: int
    tanker: int
    scout: int
    track_ids: tuple[int, ...]
    points: list
    t_ub_s: float | None
    guarantee: float | None
    dispatched_t: float
    releases: list[int]
    n_items: int
    status: str = "planned"
    drops_done: int = 0
    done_t: float | None = None
    last_drop_t: float | None = None
    flying_t: float | None = None
    release_lines: list = field(default_factory=list)  # per release: (e, n, ue, un) of its waypoint's leg


@dataclass
class ScoutTask:
    phase: str = "init"  # init, takeoff, idle, explore, travel, observe, wait_tanker, watch, revisit, done
    target_en: tuple[float, float] | None = None
    track_id: int | None = None
    since_t: float = 0.0
    deadline_t: float = math.inf
    task_id: int | None = None


@dataclass
class _TankerView:
    loads_left: int
    task: TankerTask | None = None
    staging_en: tuple[float, float] = (0.0, 0.0)
    reloading_since: float | None = None


@dataclass
class CoreStats:
    decisions: int = 0
    explore: int = 0
    exploit: int = 0
    sorties: int = 0
    drops: int = 0
    latencies_ms: list = field(default_factory=list)
    queue_ms: list = field(default_factory=list)
    detections: int = 0
    bad_detections: int = 0
    plan_failures: int = 0
    links_lost: int = 0


class MissionCore:
    """See the module docstring. ``policy`` has ``act(inp, rng) -> int`` and a ``name``."""

    def __init__(self, scenario, policy, actuator: Actuator, sink: Callable[[str, dict], None], *,
                 seed: int = 0, planner=None, window_s: float = 1.0, reach_m: float = 6.0):
        from policy.encoding import MapSpec

        self.sc = scenario
        self.policy = policy
        self.act = actuator
        self.sink = sink
        self.planner = planner
        self.rng = np.random.default_rng([int(seed), 7])  # the policy's generator (egreedy draws)
        self.frame = LocalFrame.from_site(scenario.site)
        self.map = MapSpec.from_scenario(scenario)
        self.tracker = FirespotTracker(scenario)
        self.views: dict[int, VehicleProxy] = {}
        self.scouts: dict[int, ScoutTask] = {}
        self.tankers: dict[int, _TankerView] = {}
        self.sweep: SweepPlan | None = None
        self.tasks: list[TankerTask] = []
        self.drop_log: list[dict] = []
        self.stats = CoreStats()
        self.window_s, self.reach_m = window_s, reach_m
        self._pending: list[Detection] = []
        self._window_end = window_s
        self._found_by: dict[int, int] = {}
        self._exploited: dict[int, int] = {}
        self._mission_acked: dict[int, float] = {}
        self._last_heartbeat_t: dict[int, float] = {}
        self.lost: dict[int, float] = {}  # sysid -> sim time its heartbeat was declared lost
        self._t = 0.0
        self._trigger_wall = self._feed_start = 0.0
        self.started = False
        self.finished = False
        self.finish_reason = ""

    # ------------------------------------------------------------------ input
    @property
    def t_s(self) -> float:
        return self._t

    def expect_fleet(self, n_scouts: int, n_tankers: int) -> None:
        self._n_expected = (n_scouts, n_tankers)

    def feed(self, sysid: int, msg, wall_t: float | None = None) -> None:
        """One vehicle message, in arrival order (``wall_t``: when it arrived, for latency)."""
        if msg.get_type() not in CORE_TYPES:
            return
        now = time.perf_counter()
        self._trigger_wall = now if wall_t is None else wall_t
        self._feed_start = now
        view = self.views.get(sysid)
        if view is None:
            if msg.get_type() != "HEARTBEAT" or msg.type == 6:  # MAV_TYPE_GCS
                return
            view = self.views[sysid] = VehicleProxy(sysid=sysid, link=None)
        view._on_message(msg, self.frame)
        self._t = max(self._t, view.t_s)
        mtype = msg.get_type()
        if mtype == "FIRE_DETECTION":
            self._on_detection(msg)
        elif mtype == "MISSION_ACK" and msg.type == 0 and getattr(msg, "mission_type", 0) == 0:
            self._mission_acked[sysid] = self._t
        elif mtype == "HEARTBEAT":
            self._last_heartbeat_t[sysid] = self._t
            if sysid in self.lost:
                self._link_event(sysid, "back", self.lost.pop(sysid))
        self._check_heartbeats()
        if not self.started:
            self._maybe_start()
            return
        if mtype in ("GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "HEARTBEAT"):
            self._flush_window()
            if sysid in self.scouts:
                self._step_scout(sysid)
            elif sysid in self.tankers:
                self._step_tanker(sysid)

    def _on_detection(self, msg) -> None:
        try:
            det = detection_from_message(msg)
        except (TypeError, ValueError, AttributeError):
            self.stats.bad_detections += 1
            return
        if det.problem() is not None:
            self.stats.bad_detections += 1
            return
        self.stats.detections += 1
        self._pending.append(det)

    # ------------------------------------------------------------------ start
    def _check_heartbeats(self) -> None:
        """A vehicle without a HEARTBEAT for ``HEARTBEAT_TIMEOUT_S`` of sim time (while others'
        messages advance it) is lost: no task goes to it and the policy does not count on it
        until its heartbeat is back. On sim time, from the messages, so a replay sees the same."""
        for sysid, t_hb in self._last_heartbeat_t.items():
            if sysid not in self.lost and self._t - t_hb > HEARTBEAT_TIMEOUT_S:
                self.lost[sysid] = self._t
                self.views[sysid].link_ok = False
                self._link_event(sysid, "lost", t_hb)

    def _link_event(self, sysid: int, status: str, since_t: float) -> None:
        self.stats.links_lost += status == "lost"
        self.sink(topics.KEY_LINK, {"t": self._t, "sysid": sysid, "kind": self.views[sysid].kind, "status": status,
                                    "since_t": since_t})

    def _maybe_start(self) -> None:
        want_s, want_t = getattr(self, "_n_expected", (self.sc.scouts.count, self.sc.tankers.count))
        ready = [v for v in self.views.values() if v.has_position and v.n_heartbeats > 0]
        scouts = sorted(v.sysid for v in ready if v.kind == "scout")
        tankers = sorted(v.sysid for v in ready if v.kind == "tanker")
        if len(scouts) < want_s or len(tankers) < want_t:
            return
        self.started = True
        self.scout_ids, self.tanker_ids = scouts, tankers
        self.sweep = SweepPlan.from_scenario(self.sc, len(scouts))
        for sid in scouts:
            self.scouts[sid] = ScoutTask(phase="takeoff", since_t=self._t)
            self.act.start_scout(sid, self.sc.scouts.altitude_m)
        for tid in tankers:
            self.tankers[tid] = _TankerView(loads_left=self.sc.tankers.capacity_drops,
                                            staging_en=self.staging_point(tankers.index(tid), len(tankers)))
            self.act.start_tanker(tid, self.sc.tankers.altitude_m)
            self._stage(tid)
        self._window_end = self._t + self.window_s

    # ------------------------------------------------------------------ estimation
    def _flush_window(self) -> None:
        """Every ``window_s``: detections up to the window end go to the tracker, with the poses
        of the scouts that looked (misses for tracks under them without a detection)."""
        if self._t < self._window_end + 0.5 * self.window_s:  # late detections of the window still arrive
            return
        t_end = self._window_end
        dets = [d for d in self._pending if d.t_s <= t_end]
        self._pending = [d for d in self._pending if d.t_s > t_end]
        poses = {}
        for sid, task in self.scouts.items():
            v = self.views[sid]
            if task.phase not in ("init", "takeoff") and v.u_m > 0.5 * self.sc.scouts.altitude_m:
                poses[sid] = (v.e_m, v.n_m, max(v.u_m, 1.0))
        ids = self.tracker.update(t_end, dets, scout_poses=poses)
        for d, tid in zip(dets, ids):
            if tid is not None and tid not in self._found_by and d.scout_sysid in self.scouts:
                self._found_by[tid] = self.scout_ids.index(d.scout_sysid)
        self._window_end = t_end + self.window_s
        self.sink(topics.KEY_TRACKS, self.tracker.tracks_payload())

    # ------------------------------------------------------------------ scouts
    def _reached(self, sid: int, en) -> bool:
        v = self.views[sid]
        return math.hypot(v.e_m - en[0], v.n_m - en[1]) <= self.reach_m

    def _fly(self, sid: int, en, phase: str, **kw) -> None:
        task = self.scouts[sid]
        v = self.views[sid]
        dist = math.hypot(v.e_m - en[0], v.n_m - en[1])
        task.phase, task.target_en, task.since_t = phase, (float(en[0]), float(en[1])), self._t
        task.deadline_t = self._t + 2.0 * dist / self.sc.scouts.cruise_speed_m_s + 30.0
        for k, val in kw.items():
            setattr(task, k, val)
        self.act.goto(sid, en[0], en[1], self.sc.scouts.altitude_m)

    def _step_scout(self, sid: int) -> None:
        task, v = self.scouts[sid], self.views[sid]
        ph = task.phase
        if ph == "takeoff":
            if v.u_m >= 0.9 * self.sc.scouts.altitude_m:
                self._decide(sid)
        elif ph in ("explore", "travel"):
            if self._reached(sid, task.target_en) or self._t > task.deadline_t:
                if ph == "explore":
                    self._decide(sid)
                else:
                    task.phase, task.since_t = "observe", self._t
        elif ph in ("observe", "revisit"):
            self._follow(sid)
            if self._t - task.since_t >= self.sc.scouts.observe_time_s:
                if ph == "observe":
                    self._dispatch(sid)
                else:
                    self._decide(sid)
        elif ph == "wait_tanker":
            self._follow(sid)
            if self._t - task.since_t > self._max_tanker_wait_s() or self._free_tankers():
                self._dispatch(sid)
        elif ph == "watch":
            self._follow(sid)
            tk = self.tasks[task.task_id]
            if tk.status in ("done", "aborted") or self._t > task.deadline_t:
                task.phase, task.since_t = "revisit", self._t

    def _follow(self, sid: int) -> None:
        """Keep the observing scout over its fire as the estimate moves (a goto per 5 m of drift)."""
        task = self.scouts[sid]
        tr = self.tracker.track(task.track_id) if task.track_id is not None else None
        if tr is None:
            return
        e, n = tr.position_m
        if math.hypot(e - task.target_en[0], n - task.target_en[1]) > 5.0:
            task.target_en = (float(e), float(n))
            self.act.goto(sid, e, n, self.sc.scouts.altitude_m)

    # ------------------------------------------------------------------ decisions
    def observation_input(self, sid: int):
        """The policy's observation, built with ``policy.encoding`` from the team's estimates."""
        from policy.encoding import KnownFire, ObservationInput, TankerInfo

        busy = {tid for t in self.tasks if t.status not in ("done", "aborted") for tid in t.track_ids}
        fires = []
        for tr in self.tracker.confirmed_tracks():
            vel = tr.velocity_m_s
            fires.append(KnownFire(
                track_id=tr.id, e_m=float(tr.x[0]), n_m=float(tr.x[1]), intensity_kw_m=float(tr.intensity_kw_m),
                pos_std_m=float(tr.position_std_m), exploited_count=self._exploited.get(tr.id, 0),
                being_serviced=tr.id in busy, found_by=self._found_by.get(tr.id, -1),
                speed_m_s=float(math.hypot(*vel)), speed_std_m_s=0.1))
        tankers = []
        for tid, tv in self.tankers.items():
            v = self.views[tid]
            free_at = self._t
            if tv.task is not None and tv.task.status not in ("done", "aborted"):
                free_at = tv.task.dispatched_t + (tv.task.t_ub_s or 0.0)
            loads = 0 if tid in self.lost else tv.loads_left  # a lost tanker: nothing the policy can count on
            tankers.append(TankerInfo(e_m=v.e_m, n_m=v.n_m, free_at_s=max(free_at, self._t), loads_left=loads))
        return ObservationInput(
            t_s=self._t, map=self.map, fires=tuple(fires),
            scouts_e_n=tuple((self.views[s].e_m, self.views[s].n_m) for s in self.scout_ids),
            tankers=tuple(tankers), agent_index=self.scout_ids.index(sid),
            explore_progress=self.sweep.progress(self.scout_ids.index(sid)))

    def _decide(self, sid: int) -> None:
        from policy.encoding import action_options

        inp = self.observation_input(sid)
        choice = int(self.policy.act(inp, self.rng))
        opts = action_options(inp)
        if not 0 <= choice < len(opts):
            choice = 0
        opt = opts[choice]
        q = getattr(self.policy, "last_q_values", None)
        self.stats.decisions += 1
        if opt.kind == "explore":
            self.stats.explore += 1
            v = self.views[sid]
            leg = self.sweep.next_leg(self.scout_ids.index(sid), (v.e_m, v.n_m), t_s=self._t)
            self._fly(sid, leg, "explore", track_id=None)
        else:
            self.stats.exploit += 1
            self._exploited[opt.track_id] = self._exploited.get(opt.track_id, 0) + 1
            tr = self.tracker.track(opt.track_id)
            self._fly(sid, tuple(tr.position_m), "travel", track_id=opt.track_id)
        t_done = time.perf_counter()
        latency_ms = (t_done - self._trigger_wall) * 1e3
        self.stats.latencies_ms.append(latency_ms)
        self.stats.queue_ms.append((self._feed_start - self._trigger_wall) * 1e3)
        self.sink(topics.KEY_DECISION, {
            "t": self._t, "scout": sid, "action": opt.kind, "track_id": None if opt.kind == "explore" else opt.track_id,
            "policy": getattr(self.policy, "name", "?"), "q_values": None if q is None else [float(x) for x in q],
            "n_options": len(opts), "tanker": None, "t_ub_s": None, "teb": [], "guarantee": None, "n_points": 0,
            "cut_reason": None, "latency_ms": latency_ms, "queue_ms": (self._feed_start - self._trigger_wall) * 1e3,
            "stage": "choose"})

    def _free_tankers(self) -> list[int]:
        """Tankers with retardant, no open task, a live link and back at their staging point
        (from there a drop run's run-in is on the way in; see ``staging_point``)."""
        near = 2.0 * self.turn_radius_m()
        out = []
        for tid, tv in self.tankers.items():
            v = self.views[tid]
            if tv.loads_left <= 0 or tid in self.lost or tv.reloading_since is not None:
                continue
            if tv.task is not None and tv.task.status not in ("done", "aborted"):
                continue
            if math.hypot(v.e_m - tv.staging_en[0], v.n_m - tv.staging_en[1]) <= near:
                out.append(tid)
        return out

    def _max_tanker_wait_s(self) -> float:
        """How long an observing scout waits for a tanker to get back to staging."""
        r = self.turn_radius_m()
        return max(2 * self.sc.scouts.observe_time_s, 2.0 * 9.0 * r / self.sc.tankers.cruise_speed_m_s)

    def _dispatch(self, sid: int) -> None:
        """After observing: ask the planner for a tanker and waypoints, hand the mission over."""
        task = self.scouts[sid]
        tr = self.tracker.track(task.track_id) if task.track_id is not None else None
        if tr is None:  # the fire went out (or was clutter) while we looked: decide again
            self._decide(sid)
            return
        free = self._free_tankers()
        if not free:
            if task.phase != "wait_tanker":
                task.phase, task.since_t = "wait_tanker", self._t
                return
            self._decide(sid)
            return
        t0 = time.perf_counter()
        result = self.planner.plan(self, tr, free)
        plan_ms = (time.perf_counter() - t0) * 1e3
        dec = {"t": self._t, "scout": sid, "action": "exploit", "track_id": tr.id,
               "policy": getattr(self.policy, "name", "?"), "q_values": None, "n_options": 0,
               "tanker": None, "t_ub_s": None, "teb": [], "guarantee": None, "n_points": 0, "cut_reason": None,
               "latency_ms": plan_ms, "stage": "dispatch"}
        if result is None or not result.plan.points:
            self.stats.plan_failures += 1
            dec["cut_reason"] = None if result is None else result.plan.cut_reason
            self.sink(topics.KEY_DECISION, dec)
            task.phase, task.since_t = "revisit", self._t
            return
        tid, plan = result.tanker_id, result.plan
        tv = self.tankers[tid]
        pts = list(plan.points)[: tv.loads_left]
        home = (self.sc.site.airbase_e_m, self.sc.site.airbase_n_m)
        v = self.views[tid]
        tks = self.sc.tankers
        wps, rel_idx = drop_run((v.e_m, v.n_m, math.radians(v.heading_deg)), pts, tks.run_in_m,
                                retardant_throw_m(tks.cruise_speed_m_s, tks.altitude_m))
        items, releases = mission_items(self.frame, home, wps, rel_idx, tks.altitude_m,
                                        end_en=None)
        ids = tuple(sorted({i for p in pts for i in p.track_ids}))
        tk = TankerTask(task_id=len(self.tasks), tanker=tid, scout=sid, track_ids=ids, points=pts,
                        t_ub_s=plan.t_ub_s, guarantee=plan.guarantee, dispatched_t=self._t, releases=releases,
                        n_items=len(items), release_lines=[(*wps[i], math.sin(p.heading_rad), math.cos(p.heading_rad))
                                                           for i, p in zip(rel_idx, pts)])
        self.tasks.append(tk)
        tv.task = tk
        self.stats.sorties += 1
        self.act.fly_mission(tid, items)
        tk.status = "uploaded"
        dec.update(tanker=tid, t_ub_s=plan.t_ub_s, teb=[float(p.teb) for p in pts], guarantee=plan.guarantee,
                   n_points=len(pts), cut_reason=plan.cut_reason)
        self.sink(topics.KEY_DECISION, dec)
        self._publish_task(tk)
        margin = 60.0 + 2 * math.pi * turn_radius_m(tks.cruise_speed_m_s, tks.bank_max_deg) / tks.cruise_speed_m_s
        task.phase, task.since_t, task.task_id = "watch", self._t, tk.task_id
        task.deadline_t = self._t + (plan.t_ub_s or 0.0) + margin

    # ------------------------------------------------------------------ tankers
    def _step_tanker(self, tid: int) -> None:
        tv, v = self.tankers[tid], self.views[tid]
        if tv.reloading_since is not None:
            self._check_reload(tid)
        tk = tv.task
        if tk is None or tk.status in ("done", "aborted"):
            return
        auto = v.custom_mode == PlaneMode.AUTO
        acked = self._mission_acked.get(tid, -math.inf) >= tk.dispatched_t
        if tk.status == "uploaded" and auto and acked and v.mission_seq >= 1:
            tk.status = "flying"
            tk.flying_t = self._t
            v.mission_reached = -1  # MISSION_ITEM_REACHED of the previous mission must not count
            self._publish_task(tk)
        if tk.status not in ("flying", "drop"):
            if self._t - tk.dispatched_t > 120.0:  # never started: the upload failed
                self._finish_task(tk, "aborted")
            return
        def released(seq):  # past the release item, or the autopilot reported reaching it
            return v.mission_seq > seq or v.mission_reached >= seq

        while tk.drops_done < len(tk.releases) and released(tk.releases[tk.drops_done]):
            self._record_drop(tk, v)
        if tk.drops_done == len(tk.releases) or not auto:
            self._finish_task(tk, "done" if tk.drops_done else "aborted")

    def handover_estimate_s(self) -> float:
        """Sim seconds from dispatch until the tanker flies the mission: the median of the
        sorties so far (2 s before the first)."""
        past = [t.flying_t - t.dispatched_t for t in self.tasks if t.flying_t is not None]
        return float(np.median(past)) if past else 2.0

    def turn_radius_m(self) -> float:
        tks = self.sc.tankers
        return turn_radius_m(tks.cruise_speed_m_s, tks.bank_max_deg)

    def staging_point(self, k: int, n: int) -> tuple[float, float]:
        """Where idle tankers loiter: towards the airbase, far enough out that a drop run's
        straight run-in (``drop_run``) lies on the way in, so the flown path is about as long
        as the planner's (tankers spread 20 degrees apart): beyond half the map diagonal from the
        map centre by the run-in, the loiter radius the tanker circles on (WP_LOITER_RAD as the
        SITL sets it: 600 m or 1.15 turn radii) and two turn radii, so that from anywhere on its
        loiter circle the tanker can turn towards the fire and meet the run-in's start on the
        straight (the autopilot flies direct to a waypoint; it cannot fly a tight Dubins turn
        onto the line just before it)."""
        w, h = self.sc.map.width_m, self.sc.map.height_m
        ce, cn = w / 2, h / 2
        be, bn = self.sc.site.airbase_e_m - ce, self.sc.site.airbase_n_m - cn
        base = math.atan2(be, bn) if math.hypot(be, bn) > 1.0 else math.radians(225.0)
        ang = base + math.radians(20.0) * (k - (n - 1) / 2)
        r = self.turn_radius_m()
        tks = self.sc.tankers
        hold = holding_radius_m(tks.cruise_speed_m_s, tks.bank_max_deg)
        dist = tks.run_in_m + hold + 2.0 * r + 0.5 * math.hypot(w, h)
        return ce + dist * math.sin(ang), cn + dist * math.cos(ang)

    def _stage(self, tid: int) -> None:
        e, n = self.tankers[tid].staging_en
        self.act.stage(tid, e, n, self.sc.tankers.altitude_m)

    def _check_reload(self, tid: int) -> None:
        """Reloaded when the autopilot says so (STATUSTEXT), or after the worst-case time."""
        tv, v = self.tankers[tid], self.views[tid]
        said = any(t >= tv.reloading_since and "reloaded" in str(txt).lower() for t, _, txt in v.statustexts)
        tk = self.sc.tankers
        far_m = math.hypot(self.sc.site.airbase_e_m - v.e_m, self.sc.site.airbase_n_m - v.n_m)
        far_s = 2.0 * far_m / tk.cruise_speed_m_s
        if said or self._t - tv.reloading_since > tk.reload_time_s + far_s + 300.0:
            tv.loads_left = tk.capacity_drops
            tv.reloading_since = None
            self._stage(tid)

    def _record_drop(self, tk: TankerTask, v) -> None:
        line = tk.release_lines[tk.drops_done] if tk.drops_done < len(tk.release_lines) else None
        tk.drops_done += 1
        tk.status = "drop"
        tk.last_drop_t = self._t
        self.tankers[tk.tanker].loads_left -= 1
        self.stats.drops += 1
        rel = self.release_estimate(v, line)
        self.drop_log.append({"t": self._t, "tanker": tk.tanker, "task_id": tk.task_id, "drop_e_m": v.e_m,
                              "drop_n_m": v.n_m, "heading_deg": v.heading_deg, **rel})
        self._publish_task(tk, drop_e_m=v.e_m, drop_n_m=v.n_m, heading_deg=v.heading_deg, **rel)

    def release_estimate(self, v, line) -> dict:
        """Where the tanker released and where the retardant lands, from what the vehicle reported.

        The autopilot releases when it reaches the release waypoint, i.e. on the finish line
        through it (perpendicular to the run-in; its acceptance radius is 3 m). The last
        GLOBAL_POSITION_INT (position, velocity, ``time_boot_ms``) is moved along its velocity to
        that line: the release point and time. The footprint centre is the release point plus
        the retardant's throw along the ground track (``models.aircraft.drop_footprint``, the drop-calculator
        model the mission plans with). At 4 Hz telemetry the last position is up to 15 m and,
        when the MISSION_CURRENT that reports the release overtakes it, more off."""
        gs = math.hypot(v.ve_m_s, v.vn_m_s)
        e, n, t = v.e_m, v.n_m, v.position_t_s
        if line is not None and gs > 1.0:
            we, wn, ue, un = line
            closing = v.ve_m_s * ue + v.vn_m_s * un
            if closing > 1.0:
                dt = ((we - e) * ue + (wn - n) * un) / closing
                if abs(dt) <= 5.0:  # else the line is not the one flown: keep the report
                    e, n, t = e + v.ve_m_s * dt, n + v.vn_m_s * dt, t + dt
        tks = self.sc.tankers
        fp = drop_footprint(e, n, max(v.u_m, 0.0) if math.isfinite(v.u_m) else tks.altitude_m, v.ve_m_s, v.vn_m_s,
                            tks.drop_length_m, tks.drop_width_m, fallback_track_rad=math.radians(v.heading_deg))
        return {"release_e_m": e, "release_n_m": n, "release_t_s": t,
                "footprint_e_m": fp.center_e_m, "footprint_n_m": fp.center_n_m,
                "footprint_heading_deg": math.degrees(fp.heading_rad) % 360.0}

    def _finish_task(self, tk: TankerTask, status: str) -> None:
        tk.status, tk.done_t = status, self._t
        extra = {}
        if status == "done":
            end = tk.last_drop_t if tk.last_drop_t is not None else self._t
            extra["service_time_s"] = end - tk.dispatched_t
        self._publish_task(tk, **extra)
        tv = self.tankers[tk.tanker]
        if tv.loads_left > 0:
            self._stage(tk.tanker)
        else:  # empty: the mission ends, the autopilot goes RTL and reloads at the airbase
            tv.reloading_since = self._t

    def _publish_task(self, tk: TankerTask, **extra) -> None:
        pts = [p.to_dict() if hasattr(p, "to_dict") else dict(p) for p in tk.points]
        for p in pts:
            p["track_ids"] = list(p.get("track_ids", []))
        payload = {"t": self._t, "tanker": tk.tanker, "task_id": tk.task_id, "status": tk.status, "points": pts,
                   "t_ub_s": tk.t_ub_s, "guarantee": tk.guarantee, "dispatched_t": tk.dispatched_t,
                   "scout": tk.scout, "track_ids": list(tk.track_ids), "drops_done": tk.drops_done}
        payload.update(extra)
        self.sink(topics.key_tasks(tk.tanker), payload)

    # ------------------------------------------------------------------ end
    def believed_done(self) -> bool:
        """The team's own view: every scout swept its whole chunk since the last fire it knew of
        died, no track is left and no tanker task is open."""
        if not self.started or self.tracker.tracks:
            return False
        if any(t.status not in ("done", "aborted") for t in self.tasks):
            return False
        last_gone = max((t for t, _, _ in self.tracker.removed), default=0.0)
        return self.sweep.all_covered_since(last_gone)

    def mode_names(self) -> dict[int, str]:
        return {sid: v.mode for sid, v in sorted(self.views.items())}


_ = CopterMode  # scouts' modes are named through VehicleProxy.mode
