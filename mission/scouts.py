"""The scout state machine: take-off, the policy's explore/exploit choice, observing, dispatch.

Per scout: ``takeoff`` -> idle -> the policy chooses (the same ``policy.encoding`` observation as
the learning environment) ->

* explore: ``explore`` the next leg of its sweep chunk (``mission.explore_legs``) -> idle when reached;
* exploit: ``travel`` to the fire -> ``observe`` it ``observe_time_s`` (following the estimate)
  -> ask the planner for a tanker and a waypoint list under TEB/T_UB and hand it to the tanker
  machine -> what ``during_service`` says (``policy.dispatch.DURING_SERVICE``, the learning
  environment's setting; ``--during-service``):

  - "explore" (default, paper Sec. V-B): idle at once - the policy decides again while the
    tanker serves (the fire is ``being_serviced`` in its observation until the task ends);
  - "hold" (the ablation): ``watch`` over the fire until the task is done (or its T_UB plus a
    margin runs out) -> ``revisit``: observe once more -> idle.

  With no free tanker it waits over the fire (``wait_tanker``) until one is back at staging, at
  most the time to fly there and back.

Idle is a moment, not a phase: the next choice is made at once. The machine reads the fleet's
mirrors (``mission.vehicle_state``) and the tracker, commands through an actuator and publishes
each choice and dispatch on ``firefight/decision``.

Lost scouts (``mission.vehicle_state.FleetState``: silent or reporting a failure) leave the team:
they are no longer "looking" (no misses from a last known position), the policy no longer sees
them, the sweep pattern is split again among the scouts left (``SweepPlan.resplit``), the fires
they found count as found by the nearest scout left, and the fire a lost scout was travelling to,
observing or waiting on is handed over: the next scout to decide flies to it and observes it
(``stage`` "handover" on ``firefight/decision``). Tracks stay in the team's tracker. A task
re-opened by the tanker machine (its tanker lost or sent home) is re-planned the same way: the
scout watching it observes again and dispatches to another tanker, or the fire is handed over.
A scout that is back is taken in again: re-split, and it decides (or takes off again).

Battery rotation (the team's ground crew swaps batteries at home, ``sitl.vehicles``): a scout whose
remaining battery is below what it needs to fly home and land plus a reserve
(:func:`battery_short`) leaves the team exactly as a lost scout does (its fire handed over, its
found fires to the others, the sweep re-split) but is not lost: the machine no longer expects it
airborne (``FleetState.expect_airborne``), sends it home (RTL: it lands and disarms where it
armed; ``home`` phase, RTL sent again while it is not in RTL) and waits on the ground (``swap``)
for the "Battery swapped" STATUSTEXT and a full battery (SYS_STATUS/BATTERY_STATUS), then starts
it again (``takeoff``) and takes it back into the team (re-split; counted in
``MissionStats.scout_battery_swaps``).

Deviations from the paper (also in docs/GROUND_STATION.md):
* the observation time before planning is the scenario's ``observe_time_s`` (the paper leaves it
  implicit: the perception agent must estimate the target before the action agent is sent);
* with ``during_service="hold"`` the scout waits over the fire until the tanker's task ends (or
  its T_UB, plus a margin, runs out) and observes once more before its next decision (the
  environment's hold waits for the T_UB itself); with "explore" nobody watches the fire during
  the sortie (its drop points are fixed at the upload either way): its track coasts until a
  camera sees it again, and a fire the drops put out keeps its track until a scout looks there
  (misses remove it; the policy may choose it again once the task is over).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from contracts import topics
from contracts.vehicle import CopterMode
from estimators import FirespotTracker

from .drop_geometry import loiter_lap_s
from .explore_legs import SweepPlan
from .stats import MissionStats
from .tankers import MAX_TAKEOFF_ATTEMPTS, TAKEOFF_RETRY_S, TankerMachine
from .vehicle_state import FleetState

if TYPE_CHECKING:
    from .actuator import Actuator

__all__ = ["ScoutMachine", "ScoutTask", "WATCH_MARGIN_S", "BATTERY_RESERVE_S", "battery_home_s", "battery_short"]

#: Seconds a watching scout waits beyond the task's T_UB (plus one loiter lap) before it gives up.
WATCH_MARGIN_S = 60.0
#: Battery seconds (at hover power) a scout must still have when it lands at home.
BATTERY_RESERVE_S = 120.0
#: Power in cruise relative to hover (the SITL's battery model: ``(throttle / hover) ** 1.5``; the
#: F450 at 10 m/s needs some 20 % more throttle than in hover) plus margin: flying home costs more
#: battery seconds than its duration.
CRUISE_DRAW = 1.5
#: Mean descent speed (m/s) of the copter's landing (faster high up, 0.5 m/s below LAND_ALT_LOW).
LAND_DESCENT_M_S = 1.0
#: Sim seconds a scout sent home may stay out of RTL before the RTL is sent again (a lost command).
HOME_RESEND_S = 10.0
#: Sim seconds a scout at home with a full battery waits for its "Battery swapped" STATUSTEXT (a
#: lost datagram) before it is started anyway.
SWAP_TEXT_WAIT_S = 30.0
#: The phases in which a scout flies for the team (the battery rule applies).
_FLYING = ("explore", "travel", "observe", "wait_tanker", "watch", "revisit")


def battery_home_s(scenario, dist_home_m: float) -> float:
    """Battery seconds (at hover power, the unit of ``scouts.battery_s``) a scout ``dist_home_m``
    from home needs to fly there at cruise speed, land (``LAND_DESCENT_M_S`` from its altitude)
    and still have ``BATTERY_RESERVE_S`` left: ``CRUISE_DRAW * (d / v + h / v_land) + reserve``."""
    sc = scenario.scouts
    fly_s = dist_home_m / sc.cruise_speed_m_s + sc.altitude_m / LAND_DESCENT_M_S
    return CRUISE_DRAW * fly_s + BATTERY_RESERVE_S


def battery_short(scenario, battery_pct: float, dist_home_m: float) -> bool:
    """Whether a scout reporting ``battery_pct`` (SYS_STATUS; negative: unknown, never short) must
    go home now: its battery seconds left (``scouts.battery_s * pct / 100``) are fewer than
    :func:`battery_home_s`."""
    if battery_pct < 0:
        return False
    return scenario.scouts.battery_s * battery_pct / 100.0 < battery_home_s(scenario, dist_home_m)


@dataclass
class ScoutTask:
    phase: str = "init"  # init, takeoff, explore, travel, observe, wait_tanker, watch, revisit, lost, home, swap
    target_en: tuple[float, float] | None = None
    track_id: int | None = None
    since_t: float = 0.0
    deadline_t: float = math.inf
    task_id: int | None = None
    starts: int = 1  # take-off commands sent (a scout left disarmed on the ground is started again)


class ScoutMachine:
    """See the module docstring. ``policy`` has ``act(inp, rng) -> int`` and a ``name``;
    ``planner`` has ``plan(track, free_tankers, tracker, tankers) -> Allocation | None``
    (``mission.planning.PlannerBridge``)."""

    def __init__(self, scenario, fleet: FleetState, tracker: FirespotTracker, tankers: TankerMachine, policy,
                 planner, actuator: Actuator, publish: Callable[[str, dict], None], stats: MissionStats, *,
                 seed: int = 0, reach_m: float = 6.0, during_service: str | None = None):
        from policy.dispatch import DEFAULT_DURING_SERVICE, check_during_service
        from policy.encoding import MapSpec

        #: the scout after its hand-over: "explore" or "hold" (``policy.dispatch.DURING_SERVICE``)
        self.during_service = check_during_service(during_service or DEFAULT_DURING_SERVICE)

        self.sc = scenario
        self.fleet = fleet
        self.tracker = tracker
        self.tankers = tankers
        self.policy = policy
        self.planner = planner
        self.act = actuator
        self.publish = publish
        self.stats = stats
        self.reach_m = reach_m
        self.rng = np.random.default_rng([int(seed), 7])  # the policy's generator (egreedy draws)
        self.map = MapSpec.from_scenario(scenario)
        self.tasks: dict[int, ScoutTask] = {}
        self.ids: list[int] = []  # every scout of the mission
        self.active: list[int] = []  # the scouts not lost, in ``ids`` order (the policy's team, the sweep's split)
        self.sweep: SweepPlan | None = None
        self.found_by: dict[int, int] = {}  # track id -> sysid of the scout whose detection made it
        self.handover: list[int] = []  # track ids a lost scout (or a re-opened task) left for the others
        self.exploited: dict[int, int] = {}  # track id -> how often a scout chose it
        self.home_en: dict[int, tuple[float, float]] = {}  # sysid -> where it took off (its RTL home)
        self._sweep_left: dict[int, SweepPlan] = {}  # sysid -> the sweep when it went home for a battery
        self._arrived_wall = self._taken_wall = 0.0

    def __contains__(self, sysid: int) -> bool:
        return sysid in self.tasks

    def start(self, scout_ids: list[int]) -> None:
        """Split the sweep among the scouts and send each up."""
        self.ids = list(scout_ids)
        self.active = list(self.ids)
        self.sweep = SweepPlan.from_scenario(self.sc, len(self.ids))
        for sid in self.ids:
            self._note_home(sid)
            self.tasks[sid] = ScoutTask(phase="takeoff", since_t=self.fleet.t_s)
            self.act.start_scout(sid, self.sc.scouts.altitude_m)

    def _note_home(self, sid: int) -> None:
        """The scout is on the ground about to arm: there is its home (ArduCopter sets it at arming)."""
        v = self.fleet.views.get(sid)
        if v is not None and v.has_position:
            self.home_en[sid] = (v.e_m, v.n_m)

    # ------------------------------------------------------------------ for the estimator
    def looking_poses(self) -> dict[int, tuple[float, float, float]]:
        """Scouts whose camera looks at the ground (airborne, past take-off, not lost, and with a
        position report of the last ``2 s``): sysid -> (e, n, u). A silent scout's last position
        is no evidence that nothing burns there."""
        poses = {}
        for sid in self.active:
            task, v = self.tasks[sid], self.fleet.views[sid]
            fresh = v.position_t_s >= self.fleet.t_s - 2.0
            if task.phase not in ("init", "takeoff") and fresh and v.u_m > 0.5 * self.sc.scouts.altitude_m:
                poses[sid] = (v.e_m, v.n_m, max(v.u_m, 1.0))
        return poses

    def note_found(self, track_id: int | None, scout_sysid: int) -> None:
        """The first detection that went to a track names its finder (the policy's ``found_by``)."""
        if track_id is not None and track_id not in self.found_by and scout_sysid in self.tasks:
            self.found_by[track_id] = scout_sysid

    # ------------------------------------------------------------------ the machine
    def step(self, sid: int, arrived_wall: float, taken_wall: float) -> None:
        """Advance scout ``sid`` after one of its messages (that arrived at ``arrived_wall`` and
        the loop took at ``taken_wall``, ``time.perf_counter`` seconds: a decision's latency)."""
        self._arrived_wall, self._taken_wall = arrived_wall, taken_wall
        if sid not in self.active:
            if sid in self.tasks and self.tasks[sid].phase in ("home", "swap"):
                self._step_home(sid)
            return
        task, v = self.tasks[sid], self.fleet.views[sid]
        t = self.fleet.t_s
        ph = task.phase
        if ph in _FLYING and v.has_position and sid in self.home_en:
            home = self.home_en[sid]
            if battery_short(self.sc, v.battery_pct, math.hypot(v.e_m - home[0], v.n_m - home[1])):
                self.send_home(sid)
                return
        if ph == "takeoff":
            if v.u_m >= 0.9 * self.sc.scouts.altitude_m:
                self.fleet.expect_airborne.add(sid)  # from now on, landed or disarmed means lost
                self._decide(sid)
            elif (not v.armed and v.n_heartbeats and t - task.since_t >= TAKEOFF_RETRY_S
                  and task.starts < MAX_TAKEOFF_ATTEMPTS and not (v.has_position and v.u_m > 5.0)):
                # still on the ground, disarmed: its arm or take-off was lost (the autopilot
                # disarms an armed copter that does not take off within 10 sim s): again
                task.starts += 1
                task.since_t = t
                self.stats.takeoff_retries += 1
                self.act.start_scout(sid, self.sc.scouts.altitude_m)
        elif ph in ("explore", "travel"):
            if self._reached(sid, task.target_en) or t > task.deadline_t:
                if ph == "explore":
                    self._decide(sid)
                else:
                    task.phase, task.since_t = "observe", t
        elif ph in ("observe", "revisit"):
            self._follow(sid)
            if t - task.since_t >= self.sc.scouts.observe_time_s:
                if ph == "observe":
                    self._dispatch(sid)
                else:
                    self._decide(sid)
        elif ph == "wait_tanker":
            self._follow(sid)
            if t - task.since_t > self.max_tanker_wait_s() or self.tankers.free():
                self._dispatch(sid)
        elif ph == "watch":
            self._follow(sid)
            tk = self.tankers.tasks[task.task_id]
            if not tk.is_open or t > task.deadline_t:
                task.phase, task.since_t = "revisit", t

    def _reached(self, sid: int, en) -> bool:
        v = self.fleet.views[sid]
        return math.hypot(v.e_m - en[0], v.n_m - en[1]) <= self.reach_m

    def _fly(self, sid: int, en, phase: str, **kw) -> None:
        task, v, t = self.tasks[sid], self.fleet.views[sid], self.fleet.t_s
        dist = math.hypot(v.e_m - en[0], v.n_m - en[1])
        task.phase, task.target_en, task.since_t = phase, (float(en[0]), float(en[1])), t
        task.deadline_t = t + 2.0 * dist / self.sc.scouts.cruise_speed_m_s + 30.0
        for k, val in kw.items():
            setattr(task, k, val)
        self.act.goto(sid, en[0], en[1], self.sc.scouts.altitude_m)

    def _follow(self, sid: int) -> None:
        """Keep the observing scout over its fire as the estimate moves (a goto per 5 m of drift)."""
        task = self.tasks[sid]
        tr = self.tracker.track(task.track_id) if task.track_id is not None else None
        if tr is None:
            return
        e, n = tr.position_m
        if math.hypot(e - task.target_en[0], n - task.target_en[1]) > 5.0:
            task.target_en = (float(e), float(n))
            self.act.goto(sid, e, n, self.sc.scouts.altitude_m)

    def max_tanker_wait_s(self) -> float:
        """How long an observing scout waits for a tanker to get back to staging (``policy.dispatch``)."""
        from policy.dispatch import max_tanker_wait_s

        return max_tanker_wait_s(self.sc)

    # ------------------------------------------------------------------ decisions
    def observation_input(self, sid: int):
        """The policy's observation, built with ``policy.encoding`` from the team's estimates."""
        from policy.dispatch import known_fire, speed_std_from_cov
        from policy.encoding import ObservationInput, TankerInfo

        busy = self.tankers.busy_track_ids()
        team = self.active if sid in self.active else [*self.active, sid]
        finder = {i: team.index(s) for i, s in self.found_by.items() if s in team}
        fires = []
        for tr in self.tracker.confirmed_tracks():  # the same row builder as the learning environment
            vel = tr.velocity_m_s
            fires.append(known_fire(
                tr.id, tr.x[0], tr.x[1], vel[0], vel[1], tr.intensity_kw_m, tr.position_std_m,
                speed_std_from_cov(tr.velocity_cov_m2_s2), exploited_count=self.exploited.get(tr.id, 0),
                being_serviced=tr.id in busy, found_by=finder.get(tr.id, -1)))
        tankers = []
        for tid, tv in self.tankers.tankers.items():
            v = self.fleet.views[tid]
            loads = 0 if not self.fleet.available(tid) else tv.loads_left  # lost: nothing the policy can count on
            left_s = self.sc.tankers.battery_s * v.battery_pct / 100.0 if v.battery_pct >= 0 else math.inf
            tankers.append(TankerInfo(e_m=v.e_m, n_m=v.n_m, free_at_s=self.tankers.free_at_s(tid), loads_left=loads,
                                      heading_rad=math.atan2(v.ve_m_s, v.vn_m_s) % (2 * math.pi),
                                      battery_left_s=left_s))  # the planner's view (policy.dispatch)
        k = team.index(sid)
        on_sweep = k < len(self.sweep.chunks)
        me = self.fleet.views[sid]
        back_s = 0.0  # the flight back to where this scout's sweep continues (the policy's explore cost)
        if on_sweep:
            re, rn = self.sweep.resume_point(k)
            back_s = math.hypot(me.e_m - re, me.n_m - rn) / self.sc.scouts.cruise_speed_m_s
        return ObservationInput(
            t_s=self.fleet.t_s, map=self.map, fires=tuple(fires),
            scouts_e_n=tuple((self.fleet.views[s].e_m, self.fleet.views[s].n_m) for s in team),
            tankers=tuple(tankers), agent_index=k,
            explore_progress=self.sweep.progress(k) if on_sweep else 0.0,
            explore_return_s=back_s if math.isfinite(back_s) else 0.0)

    def _decide(self, sid: int) -> None:
        """The idle moment: ask the policy, fly the explore leg or to the chosen fire."""
        from policy.encoding import action_options

        if self._take_handover(sid):
            return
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
            v = self.fleet.views[sid]
            leg = self.sweep.next_leg(self.active.index(sid), (v.e_m, v.n_m), t_s=self.fleet.t_s)
            self._fly(sid, leg, "explore", track_id=None)
        else:
            self.stats.exploit += 1
            self.exploited[opt.track_id] = self.exploited.get(opt.track_id, 0) + 1
            tr = self.tracker.track(opt.track_id)
            self._fly(sid, tuple(tr.position_m), "travel", track_id=opt.track_id)
        t_done = time.perf_counter()
        latency_ms = (t_done - self._arrived_wall) * 1e3
        queue_ms = (self._taken_wall - self._arrived_wall) * 1e3
        self.stats.latencies_ms.append(latency_ms)
        self.stats.queue_ms.append(queue_ms)
        self.publish(topics.KEY_DECISION, {
            "t": self.fleet.t_s, "scout": sid, "action": opt.kind,
            "track_id": None if opt.kind == "explore" else opt.track_id,
            "policy": getattr(self.policy, "name", "?"), "q_values": None if q is None else [float(x) for x in q],
            "n_options": len(opts), "tanker": None, "t_ub_s": None, "teb": [], "guarantee": None, "n_points": 0,
            "cut_reason": None, "latency_ms": latency_ms, "queue_ms": queue_ms, "stage": "choose"})

    def _dispatch(self, sid: int) -> None:
        """After observing: ask the planner for a tanker and waypoints, hand the mission over."""
        task, t = self.tasks[sid], self.fleet.t_s
        tr = self.tracker.track(task.track_id) if task.track_id is not None else None
        if tr is None:  # the fire went out (or was clutter) while we looked: decide again
            self._decide(sid)
            return
        free = self.tankers.free()
        if not free:
            if task.phase != "wait_tanker":
                task.phase, task.since_t = "wait_tanker", t
                return
            self._decide(sid)
            return
        t0 = time.perf_counter()
        result = self.planner.plan(tr, free, self.tracker, self.tankers)
        plan_ms = (time.perf_counter() - t0) * 1e3
        dec = {"t": t, "scout": sid, "action": "exploit", "track_id": tr.id,
               "policy": getattr(self.policy, "name", "?"), "q_values": None, "n_options": 0,
               "tanker": None, "t_ub_s": None, "teb": [], "guarantee": None, "n_points": 0, "cut_reason": None,
               "latency_ms": plan_ms, "stage": "dispatch"}
        if result is None or not result.plan.points:
            self.stats.plan_failures += 1
            dec["cut_reason"] = None if result is None else result.plan.cut_reason
            self.publish(topics.KEY_DECISION, dec)
            task.phase, task.since_t = "revisit", t
            return
        plan = result.plan
        tk = self.tankers.assign(result.tanker_id, plan, scout=sid)
        dec.update(tanker=tk.tanker, t_ub_s=plan.t_ub_s, teb=[float(p.teb) for p in tk.points],
                   guarantee=plan.guarantee, n_points=len(tk.points), cut_reason=plan.cut_reason)
        self.publish(topics.KEY_DECISION, dec)
        self.tankers.publish_task(tk)
        if self.during_service == "explore":  # free while the tanker serves (paper Sec. V-B)
            task.task_id = None
            self._decide(sid)
            return
        margin = WATCH_MARGIN_S + loiter_lap_s(self.sc.tankers)
        task.phase, task.since_t, task.task_id = "watch", t, tk.task_id
        task.deadline_t = t + (plan.t_ub_s or 0.0) + margin

    # ------------------------------------------------------------------ lost and back
    def _alive_unserved(self, track_id: int) -> bool:
        return self.tracker.track(track_id) is not None and track_id not in self.tankers.busy_track_ids()

    def _take_handover(self, sid: int) -> bool:
        """At a decision: fly to the nearest handed-over fire still burning and unserved, if any."""
        self.handover = [i for i in self.handover if self._alive_unserved(i)]
        if not self.handover:
            return False
        v = self.fleet.views[sid]
        tid = min(self.handover, key=lambda i: math.hypot(*(self.tracker.track(i).position_m - (v.e_m, v.n_m))))
        self.handover.remove(tid)
        tr = self.tracker.track(tid)
        self._fly(sid, tuple(tr.position_m), "travel", track_id=tid)
        self.stats.decisions += 1
        self.stats.exploit += 1
        self.exploited[tid] = self.exploited.get(tid, 0) + 1
        self.publish(topics.KEY_DECISION, {
            "t": self.fleet.t_s, "scout": sid, "action": "exploit", "track_id": tid,
            "policy": getattr(self.policy, "name", "?"), "q_values": None, "n_options": 0, "tanker": None,
            "t_ub_s": None, "teb": [], "guarantee": None, "n_points": 0, "cut_reason": None,
            "latency_ms": 0.0, "queue_ms": 0.0, "stage": "handover"})
        return True

    def _nearest_active(self, en) -> int | None:
        live = [s for s in self.active if self.fleet.views[s].has_position]
        if not live:
            return None
        return min(live, key=lambda s: math.hypot(self.fleet.views[s].e_m - en[0], self.fleet.views[s].n_m - en[1]))

    def _resplit(self) -> None:
        """The sweep pattern split again among the active scouts (each starts at its chunk's
        cell nearest to it); with none left the old split stays (nothing is believed covered)."""
        if not self.active:
            return
        poses = [(self.fleet.views[s].e_m, self.fleet.views[s].n_m) for s in self.active]
        self.sweep = self.sweep.resplit(self.sc, poses, t_s=self.fleet.t_s)

    def on_lost(self, sid: int, reason: str) -> None:
        """Scout ``sid`` is lost: out of the team; its fire and its found fires to the others."""
        self._leave_team(sid, "lost")

    def _leave_team(self, sid: int, phase: str) -> None:
        """Out of the team (lost, or home for a battery): its fire and found fires to the others,
        the sweep split again among the scouts left."""
        if sid not in self.active:
            return
        task = self.tasks[sid]
        self.active.remove(sid)
        held = task.track_id if task.phase in ("travel", "observe", "wait_tanker", "revisit") else None
        task.phase, task.since_t = phase, self.fleet.t_s
        if held is not None and self._alive_unserved(held) and held not in self.handover:
            self.handover.append(held)
            self.stats.reassignments += 1
        for track_id, finder in list(self.found_by.items()):
            if finder == sid and self.tracker.track(track_id) is not None:
                heir = self._nearest_active(self.tracker.track(track_id).position_m)
                if heir is not None:
                    self.found_by[track_id] = heir
        self._resplit()

    # ------------------------------------------------------------------ battery rotation
    def send_home(self, sid: int) -> None:
        """Battery short (:func:`battery_short`): out of the team as if lost, but expected on the
        ground, not failed; RTL (it lands and disarms at home) and wait for the swap."""
        self._leave_team(sid, "home")
        self._sweep_left[sid] = self.sweep
        self.fleet.expect_airborne.discard(sid)
        task = self.tasks[sid]
        task.track_id, task.task_id, task.target_en = None, None, self.home_en.get(sid)
        task.deadline_t = task.since_t  # when the RTL was last sent
        self.act.home_scout(sid)

    def _step_home(self, sid: int) -> None:
        task, v, t = self.tasks[sid], self.fleet.views[sid], self.fleet.t_s
        if task.phase == "home":
            if v.landed and not v.armed:
                task.phase = "swap"  # since_t stays: "Battery swapped" must come after the send-home
            elif v.custom_mode != CopterMode.RTL and t - task.deadline_t >= HOME_RESEND_S:
                task.deadline_t = t
                self.act.home_scout(sid)
            return
        if v.battery_pct < 99.0 or v.armed:
            task.deadline_t = math.inf  # not full yet: the wait for the text starts when it is
            return
        task.deadline_t = min(task.deadline_t, t)
        texted = any(ts >= task.since_t and "battery swapped" in str(txt).lower() for ts, _, txt in v.statustexts)
        if texted or t - task.deadline_t >= SWAP_TEXT_WAIT_S:
            self.stats.scout_battery_swaps += 1
            # the last scout out and the first back: its sweep goes on where it left it (a re-split
            # would start its chunk again at the cell nearest its home)
            keep = not self.active and self.sweep is self._sweep_left.pop(sid, None)
            self.active = [s for s in self.ids if s in self.active or s == sid]
            if not keep:
                self._resplit()
            self._note_home(sid)
            self.tasks[sid] = ScoutTask(phase="takeoff", since_t=t)
            self.act.start_scout(sid, self.sc.scouts.altitude_m)

    def on_back(self, sid: int) -> None:
        """Scout ``sid`` answers again and reports no failure: back in the team (a scout on its
        way home or waiting for its battery goes on doing so)."""
        if sid not in self.tasks or sid in self.active or self.tasks[sid].phase in ("home", "swap"):
            return
        self.active = [s for s in self.ids if s in self.active or s == sid]
        self._resplit()
        v = self.fleet.views[sid]
        if v.armed and v.u_m > 0.5 * self.sc.scouts.altitude_m:
            self._decide(sid)
        else:
            self.fleet.expect_airborne.discard(sid)
            self.tasks[sid] = ScoutTask(phase="takeoff", since_t=self.fleet.t_s)
            self.act.start_scout(sid, self.sc.scouts.altitude_m)

    def reopen(self, scout: int, task_id: int, track_ids: list[int]) -> None:
        """A tanker task ended before its drops (tanker lost or sent home): re-plan its fires.
        The scout watching it observes once more and dispatches again (to another tanker); the
        other fires are handed over."""
        ids = [i for i in track_ids if self.tracker.track(i) is not None]
        if not ids:
            return
        task = self.tasks.get(scout)
        if scout in self.active and task is not None and task.phase == "watch" and task.task_id == task_id:
            first = task.track_id if task.track_id in ids else ids[0]
            # it has just watched the fire: dispatch at its next message
            task.phase, task.track_id = "observe", first
            task.since_t = self.fleet.t_s - self.sc.scouts.observe_time_s
            ids.remove(first)
        for i in ids:
            if i not in self.handover:
                self.handover.append(i)
