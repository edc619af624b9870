"""The tanker state machine: staging, sorties (mission upload, AUTO, drops), reload.

Per tanker: GUIDED to its staging point -> free once back there -> a task (``uploaded`` ->
``flying`` once AUTO and the upload's MISSION_ACK are seen -> one ``drop`` per release item
passed -> ``done``, or ``aborted`` when it never started or left AUTO before a drop) -> back to
staging; a tanker with no loads left is not staged: its mission ends, the autopilot flies RTL
and reloads, and the tanker rejoins the pool on its "Reloaded" STATUSTEXT (or after a
worst-case time). It reads only the fleet's mirrors (``mission.vehicle_state``) and commands
through an actuator; each task's progress goes out on ``firefight/tasks/<sysid>``.

A sortie whose remaining drop points are all for fires the team has seen go out (``believed_out``:
the tracker removed their tracks on misses, e.g. an earlier drop of another sortie put the fire
out while a scout looked) is ended there (``done`` with the drops made, else ``aborted``;
``reason`` "targets out") and the tanker staged with the loads it kept: it does not drop
retardant on a fire known to be out (counted in ``MissionStats.drops_skipped``).

Lost tankers (``mission.vehicle_state.FleetState``: silent or reporting a failure): an open
task of a lost tanker is ended ``aborted`` (``reason`` "tanker lost") and its unreleased drop
points' tracks go to ``on_reopen(task, track_ids)`` (the scouts re-plan them with another
tanker); a lost tanker gets no task. When it is back it is staged again; if it was flying a
sortie when it went silent, the drops it may have made meanwhile are taken off its loads
(unless it reported "Reloaded" since). A tanker whose battery/fuel reports below
``TANKER_HOME_BATTERY_PCT`` is sent home (a one-waypoint mission to the airbase; at its end the
autopilot flies RTL, reloads and refuels) and gets no task until it reports "Reloaded".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from contracts import topics
from contracts.vehicle import PlaneMode
from models.aircraft import holding_radius_m

from .drop_geometry import mission_items, release_estimate, sortie_mission, staging_point, tanker_turn_radius_m
from .planning import start_track
from .stats import MissionStats
from .vehicle_state import FleetState

if TYPE_CHECKING:
    from .actuator import Actuator

__all__ = ["Tanker", "TankerMachine", "TankerTask", "UPLOAD_TIMEOUT_S", "TANKER_HOME_BATTERY_PCT", "STAGE_RESEND_S",
           "TAKEOFF_RETRY_S", "MAX_TAKEOFF_ATTEMPTS"]

#: Sim seconds a sortie may stay "uploaded" (not yet flying) before it counts as failed.
UPLOAD_TIMEOUT_S = 120.0
#: Sim seconds between checks that a staged tanker is on its way: a GUIDED position target has no
#: acknowledgement, so one lost on the link would leave the tanker circling where it was (never
#: "free", no further sortie). Not in GUIDED, or not this much closer to the staging point
#: (``STAGE_PROGRESS`` of what cruise speed flies in the interval): the target is sent again.
STAGE_RESEND_S = 20.0
STAGE_PROGRESS = 0.3
#: Sim seconds after a start (arm + take-off) before a tanker still disarmed on the ground is
#: started again (a lost command: the autopilot disarms an idle armed vehicle after 10 sim s), and
#: how many starts in all (each retry counted in ``MissionStats.takeoff_retries``).
TAKEOFF_RETRY_S = 30.0
MAX_TAKEOFF_ATTEMPTS = 5
#: Battery (fuel) percentage below which a tanker is sent home to refuel and gets no task.
TANKER_HOME_BATTERY_PCT = 20.0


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
    status: str = "planned"  # planned, uploaded, flying, drop, done, aborted
    drops_done: int = 0
    done_t: float | None = None
    last_drop_t: float | None = None
    flying_t: float | None = None
    release_lines: list = field(default_factory=list)  # per release: (e, n, ue, un) of its waypoint's leg
    reached_mark: int = 0  # the mirror's MISSION_ITEM_REACHED count when it started flying

    @property
    def is_open(self) -> bool:
        return self.status not in ("done", "aborted")


@dataclass
class Tanker:
    loads_left: int
    task: TankerTask | None = None
    staging_en: tuple[float, float] = (0.0, 0.0)
    reloading_since: float | None = None
    lost_since: float | None = None  # fleet time it was lost (None: available)
    lost_in_sortie: int = 0  # releases left on the sortie it was flying when it went silent
    stage_t: float | None = None  # fleet time the staging target was (re)sent and not yet reached
    stage_d_m: float = math.inf  # its distance to the staging point then
    start_t: float = 0.0  # fleet time of its last start (arm + take-off)
    starts: int = 0  # starts so far (MAX_TAKEOFF_ATTEMPTS)


class TankerMachine:
    """See the module docstring. ``publish(key, payload)`` is the bus (and the recorder)."""

    def __init__(self, scenario, fleet: FleetState, actuator: Actuator, publish: Callable[[str, dict], None],
                 stats: MissionStats):
        self.sc = scenario
        self.fleet = fleet
        self.act = actuator
        self.publish = publish
        self.stats = stats
        self.tankers: dict[int, Tanker] = {}
        self.tasks: list[TankerTask] = []
        self.drop_log: list[dict] = []
        #: ``(task, track_ids)`` of a task ended before all its drops (tanker lost, sent home):
        #: the mission loop points it at the scouts, which re-plan those tracks.
        self.on_reopen: Callable[[TankerTask, list[int]], None] | None = None
        #: ``track_id -> bool``: the team has seen that fire go out (the mission loop: the tracker
        #: removed the track on misses). None: never (a sortie is flown to its end).
        self.believed_out: Callable[[int], bool] | None = None

    def __contains__(self, sysid: int) -> bool:
        return sysid in self.tankers

    def start(self, tanker_ids: list[int]) -> None:
        """Take the tankers into the pool (full), start them and send each to its staging point."""
        for k, tid in enumerate(tanker_ids):
            self.tankers[tid] = Tanker(loads_left=self.sc.tankers.capacity_drops,
                                       staging_en=staging_point(self.sc, k, len(tanker_ids)))
            self.fleet.expect_airborne.add(tid)  # tankers fly the whole mission: landed/disarmed = lost
            self._start(tid)

    def _start(self, tid: int) -> None:
        tv = self.tankers[tid]
        tv.starts += 1
        tv.start_t = self.fleet.t_s
        self.act.start_tanker(tid, self.sc.tankers.altitude_m)
        self._stage(tid)

    # ------------------------------------------------------------------ what others read
    def turn_radius_m(self) -> float:
        return tanker_turn_radius_m(self.sc.tankers)

    def loiter_radius_m(self) -> float:
        """The circle a tanker holds on at its staging point (the SITL's WP_LOITER_RAD)."""
        return holding_radius_m(self.sc.tankers.cruise_speed_m_s, self.sc.tankers.bank_max_deg)

    def free(self) -> list[int]:
        """Tankers with retardant, no open task, a live link and back at their staging point
        (from there a drop run's run-in is on the way in; see ``drop_geometry.staging_point``):
        within two turn radii of it and either on their loiter circle or still on the straight
        in towards it (``planning.start_track``: the two flights the planner's start pose
        models), not while joining the circle."""
        near = 2.0 * self.turn_radius_m()
        hold, handover = self.loiter_radius_m(), self.handover_estimate_s()
        out = []
        for tid, tv in self.tankers.items():
            v = self.fleet.views[tid]
            if tv.loads_left <= 0 or not self.fleet.available(tid) or tv.reloading_since is not None:
                continue
            if tv.task is not None and tv.task.is_open:
                continue
            if math.hypot(v.e_m - tv.staging_en[0], v.n_m - tv.staging_en[1]) > near:
                continue
            if start_track(v.e_m, v.n_m, v.ve_m_s, v.vn_m_s, tv.staging_en, hold, handover) is not None:
                out.append(tid)
        return out

    def busy_track_ids(self) -> set[int]:
        """Tracks an open task serves."""
        return {i for t in self.tasks if t.is_open for i in t.track_ids}

    def free_at_s(self, tid: int) -> float:
        """When the tanker's open task should be over (its T_UB after dispatch), else now."""
        tv, t = self.tankers[tid], self.fleet.t_s
        if tv.task is not None and tv.task.is_open:
            return max(tv.task.dispatched_t + (tv.task.t_ub_s or 0.0), t)
        return t

    def handover_estimate_s(self) -> float:
        """Sim seconds from dispatch until the tanker flies the mission: the median of the
        sorties so far (2 s before the first)."""
        past = [t.flying_t - t.dispatched_t for t in self.tasks if t.flying_t is not None]
        return float(np.median(past)) if past else 2.0

    # ------------------------------------------------------------------ sorties
    def assign(self, tid: int, plan, scout: int) -> TankerTask:
        """Send tanker ``tid`` the planner's ``plan`` (its first ``loads_left`` points) for
        ``scout``; the task is ``uploaded`` (announce it with :meth:`publish_task`)."""
        tv, v = self.tankers[tid], self.fleet.views[tid]
        pts = list(plan.points)[: tv.loads_left]
        sortie = sortie_mission(self.fleet.frame, self.sc, (v.e_m, v.n_m, math.radians(v.heading_deg)), pts)
        ids = tuple(sorted({i for p in pts for i in p.track_ids}))
        tk = TankerTask(task_id=len(self.tasks), tanker=tid, scout=scout, track_ids=ids, points=pts,
                        t_ub_s=plan.t_ub_s, guarantee=plan.guarantee, dispatched_t=self.fleet.t_s,
                        releases=sortie.releases, n_items=len(sortie.items), release_lines=sortie.release_lines)
        self.tasks.append(tk)
        tv.task = tk
        tv.stage_t = None
        self.stats.sorties += 1
        self.act.fly_mission(tid, sortie.items)
        tk.status = "uploaded"
        return tk

    def step(self, tid: int) -> None:
        """Advance tanker ``tid`` after one of its messages."""
        tv, v = self.tankers[tid], self.fleet.views[tid]
        if tv.lost_since is not None:
            self._check_grounded(tid)
            return  # nothing else to do with a lost tanker until it is back
        if tv.reloading_since is not None:
            self._check_reload(tid)
        elif 0.0 <= v.battery_pct < TANKER_HOME_BATTERY_PCT:
            self.send_home(tid, "battery low")
            return
        tk = tv.task
        if tk is None or not tk.is_open:
            if tv.reloading_since is None:
                self._check_staging(tid)
            return
        t = self.fleet.t_s
        auto = v.custom_mode == PlaneMode.AUTO
        acked = self.fleet.mission_ack_t.get(tid, -math.inf) >= tk.dispatched_t
        if tk.status == "uploaded" and auto and acked and v.mission_seq >= 1:
            tk.status = "flying"
            tk.flying_t = t
            tk.reached_mark = v.n_mission_reached  # MISSION_ITEM_REACHED of the previous mission must not count
            self.publish_task(tk)
        if tk.status not in ("flying", "drop"):
            if t - tk.dispatched_t > UPLOAD_TIMEOUT_S:  # never started: the upload failed
                self._finish_task(tk, "aborted")
            return

        def released(seq):  # past the release item, or the autopilot reported reaching it
            return v.mission_seq > seq or (v.n_mission_reached > tk.reached_mark and v.mission_reached >= seq)

        while tk.drops_done < len(tk.releases) and released(tk.releases[tk.drops_done]):
            self._record_drop(tk, v)
        if tk.drops_done == len(tk.releases) or not auto:
            self._finish_task(tk, "done" if tk.drops_done else "aborted")
        elif self._rest_believed_out(tk):  # no retardant on fires known to be out: home to staging
            self.stats.drops_skipped += len(tk.releases) - tk.drops_done
            self._finish_task(tk, "done" if tk.drops_done else "aborted", reason="targets out")

    def _rest_believed_out(self, tk: TankerTask) -> bool:
        """Every fire of the sortie's drop points still to come has been seen to go out."""
        if self.believed_out is None:
            return False
        ids = {i for p in list(tk.points)[tk.drops_done:len(tk.releases)] for i in getattr(p, "track_ids", ())}
        return bool(ids) and all(self.believed_out(i) for i in ids)

    # ------------------------------------------------------------------ lost, back, home
    def _reopen(self, tk: TankerTask, reason: str) -> list[int]:
        """End the open task ``tk`` early; its unreleased points' tracks go to ``on_reopen``."""
        left = list(tk.points)[tk.drops_done:]
        ids = sorted({i for p in left for i in getattr(p, "track_ids", ())})
        tk.status, tk.done_t = "aborted", self.fleet.t_s
        self.publish_task(tk, reason=reason, reopened_track_ids=ids)
        if ids:
            self.stats.reassignments += 1
            if self.on_reopen is not None:
                self.on_reopen(tk, ids)
        return ids

    def on_lost(self, tid: int, reason: str) -> None:
        """Tanker ``tid`` is lost (silent or failed): its open task is re-opened; no task for it."""
        tv = self.tankers.get(tid)
        if tv is None or tv.lost_since is not None:
            return
        tv.lost_since = self.fleet.t_s
        tk = tv.task
        tv.lost_in_sortie = 0
        if tk is not None and tk.is_open:
            if tk.status in ("flying", "drop"):  # it may go on flying the mission and releasing
                tv.lost_in_sortie = len(tk.releases) - tk.drops_done
            self._reopen(tk, f"tanker lost ({reason})")

    def on_back(self, tid: int) -> None:
        """Tanker ``tid`` answers again (and reports no failure): back into the pool."""
        tv = self.tankers.get(tid)
        if tv is None or tv.lost_since is None:
            return
        v = self.fleet.views[tid]
        reloaded = any(t >= tv.lost_since and "reloaded" in str(txt).lower() for t, _, txt in v.statustexts)
        if reloaded:
            tv.loads_left, tv.reloading_since = self.sc.tankers.capacity_drops, None
        else:  # drops it may have made on its own meanwhile: assume the worst
            tv.loads_left = max(0, tv.loads_left - tv.lost_in_sortie)
        tv.lost_since, tv.lost_in_sortie = None, 0
        if tv.reloading_since is not None:
            return
        if tv.loads_left <= 0 or 0.0 <= v.battery_pct < TANKER_HOME_BATTERY_PCT:
            self.send_home(tid, "empty" if tv.loads_left <= 0 else "battery low")
        else:
            self._stage(tid)

    def send_home(self, tid: int, reason: str) -> None:
        """Home to reload/refuel (a waypoint over the airbase; the autopilot then flies RTL)."""
        tv = self.tankers[tid]
        if tv.task is not None and tv.task.is_open:
            self._reopen(tv.task, f"tanker sent home ({reason})")
        tv.reloading_since = self.fleet.t_s
        tv.stage_t = None
        base = (self.sc.site.airbase_e_m, self.sc.site.airbase_n_m)
        items, _ = mission_items(self.fleet.frame, base, [base], [], self.sc.tankers.altitude_m, end_en=None)
        self.act.fly_mission(tid, items)
        self.stats.sent_home += 1

    def _stage(self, tid: int) -> None:
        tv, v = self.tankers[tid], self.fleet.views[tid]
        e, n = tv.staging_en
        tv.stage_t = self.fleet.t_s
        tv.stage_d_m = math.hypot(v.e_m - e, v.n_m - n) if v.has_position else math.inf
        self.act.stage(tid, e, n, self.sc.tankers.altitude_m)

    def _check_staging(self, tid: int) -> None:
        """Every ``STAGE_RESEND_S`` until the tanker is back near its staging point: on its way
        (GUIDED and closer by ``STAGE_PROGRESS`` of a cruise leg), or the target is sent again
        (the GUIDED target has no acknowledgement; sim time, so the same under lockstep)."""
        tv, v = self.tankers[tid], self.fleet.views[tid]
        if tv.stage_t is None or not v.has_position:
            return
        d = math.hypot(v.e_m - tv.staging_en[0], v.n_m - tv.staging_en[1])
        if d <= 2.0 * self.turn_radius_m():
            tv.stage_t = None  # there: loitering at its staging point
            return
        if self.fleet.t_s - tv.stage_t < STAGE_RESEND_S:
            return
        progress_m = STAGE_PROGRESS * self.sc.tankers.cruise_speed_m_s * STAGE_RESEND_S
        if v.custom_mode == PlaneMode.GUIDED and d < tv.stage_d_m - progress_m:
            tv.stage_t, tv.stage_d_m = self.fleet.t_s, d  # on its way: look again later
            return
        self.stats.stage_resends += 1
        self._stage(tid)

    def _check_grounded(self, tid: int) -> None:
        """A tanker lost because it is disarmed on the ground (its arm or take-off was lost, or
        the autopilot disarmed it before the take-off came): started again, ``TAKEOFF_RETRY_S``
        after its last start, at most ``MAX_TAKEOFF_ATTEMPTS`` starts in all."""
        tv, v = self.tankers[tid], self.fleet.views[tid]
        if (self.fleet.lost_reason.get(tid) not in ("disarmed in flight", "landed in flight") or v.armed
                or not v.link_ok or tv.starts >= MAX_TAKEOFF_ATTEMPTS or tv.loads_left <= 0
                or self.fleet.t_s - tv.start_t < TAKEOFF_RETRY_S):
            return
        if not (v.landed or (v.has_position and v.u_m < 5.0)):
            return
        self.stats.takeoff_retries += 1
        self._start(tid)

    def _check_reload(self, tid: int) -> None:
        """Reloaded when the autopilot says so (STATUSTEXT), or after the worst-case time."""
        tv, v = self.tankers[tid], self.fleet.views[tid]
        said = any(t >= tv.reloading_since and "reloaded" in str(txt).lower() for t, _, txt in v.statustexts)
        tk = self.sc.tankers
        far_m = math.hypot(self.sc.site.airbase_e_m - v.e_m, self.sc.site.airbase_n_m - v.n_m)
        far_s = 2.0 * far_m / tk.cruise_speed_m_s
        if said or self.fleet.t_s - tv.reloading_since > tk.reload_time_s + far_s + 300.0:
            tv.loads_left = tk.capacity_drops
            tv.reloading_since = None
            self._stage(tid)

    def _record_drop(self, tk: TankerTask, v) -> None:
        line = tk.release_lines[tk.drops_done] if tk.drops_done < len(tk.release_lines) else None
        tk.drops_done += 1
        tk.status = "drop"
        tk.last_drop_t = self.fleet.t_s
        self.tankers[tk.tanker].loads_left -= 1
        self.stats.drops += 1
        rel = release_estimate(v, line, self.sc.tankers)
        self.drop_log.append({"t": self.fleet.t_s, "tanker": tk.tanker, "task_id": tk.task_id, "drop_e_m": v.e_m,
                              "drop_n_m": v.n_m, "heading_deg": v.heading_deg, **rel})
        self.publish_task(tk, drop_e_m=v.e_m, drop_n_m=v.n_m, heading_deg=v.heading_deg, **rel)

    def _finish_task(self, tk: TankerTask, status: str, **extra) -> None:
        tk.status, tk.done_t = status, self.fleet.t_s
        if status == "done":
            end = tk.last_drop_t if tk.last_drop_t is not None else self.fleet.t_s
            extra["service_time_s"] = end - tk.dispatched_t
        self.publish_task(tk, **extra)
        tv = self.tankers[tk.tanker]
        if tv.loads_left > 0:
            self._stage(tk.tanker)
        else:  # empty: the mission ends, the autopilot goes RTL and reloads at the airbase
            tv.reloading_since = self.fleet.t_s

    def publish_task(self, tk: TankerTask, **extra) -> None:
        pts = [p.to_dict() if hasattr(p, "to_dict") else dict(p) for p in tk.points]
        for p in pts:
            p["track_ids"] = list(p.get("track_ids", []))
        payload = {"t": self.fleet.t_s, "tanker": tk.tanker, "task_id": tk.task_id, "status": tk.status, "points": pts,
                   "t_ub_s": tk.t_ub_s, "guarantee": tk.guarantee, "dispatched_t": tk.dispatched_t,
                   "scout": tk.scout, "track_ids": list(tk.track_ids), "drops_done": tk.drops_done}
        payload.update(extra)
        self.publish(topics.key_tasks(tk.tanker), payload)
