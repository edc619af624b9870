"""The mission loop: the paper's hierarchy driven by MAVLink telemetry, on sim time.

:class:`MissionLoop` is fed the vehicles' MAVLink messages one by one, in arrival order
(:meth:`MissionLoop.feed`), and wires the parts that act on them:

* ``mission.vehicle_state.FleetState``: the mirror of every vehicle, the sim clock, heartbeat loss;
* ``mission.detections.DetectionWindows``: FIRE_DETECTIONs to ``estimators.FirespotTracker``;
* ``mission.scouts.ScoutMachine``: take-off, the policy's choice, observing, dispatch;
* ``mission.tankers.TankerMachine``: staging, sorties, drops, reload;
* the end test (:meth:`MissionLoop.believed_done`).

Commands go out through an actuator (``mission.actuator``), payloads (tracks, decisions, tasks,
link events) through a sink. The loop never receives ground truth: the referee's channel
reaches the recorder and the scorer, not this class. Given the same message sequence, scenario,
policy and seed it makes the same decisions (tests replay a recorded run through a fresh loop).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from contracts import topics
from estimators import FirespotTracker
from models.geo import LocalFrame

from .detections import DetectionWindows
from .scouts import ScoutMachine
from .stats import MissionStats
from .tankers import TankerMachine
from .vehicle_state import FleetState

if TYPE_CHECKING:
    from .actuator import Actuator

__all__ = ["LOOP_MESSAGE_TYPES", "MissionLoop"]

#: The messages the loop reads; it ignores every other type (ATTITUDE, VFR_HUD, GPS_RAW_INT ...
#: are half the traffic), so the ground station does not even queue them for it.
LOOP_MESSAGE_TYPES = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS",
                                "MISSION_CURRENT", "MISSION_ITEM_REACHED", "MISSION_ACK", "EXTENDED_SYS_STATE",
                                "STATUSTEXT", "FIRE_DETECTION"})
#: The messages after which the sender's state machine takes a step.
_STEP_TYPES = frozenset({"GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "HEARTBEAT"})


class MissionLoop:
    """See the module docstring. ``policy`` has ``act(inp, rng) -> int`` and a ``name``; ``planner``
    is a ``mission.planning.PlannerBridge``; ``during_service``: the scout after its hand-over
    (``policy.dispatch.DURING_SERVICE``; None = ``DEFAULT_DURING_SERVICE``, "explore")."""

    def __init__(self, scenario, policy, actuator: Actuator, sink: Callable[[str, dict], None], *,
                 seed: int = 0, planner=None, window_s: float = 1.0, reach_m: float = 6.0,
                 during_service: str | None = None):
        self.sc = scenario
        self.sink = sink
        self.fleet = FleetState(LocalFrame.from_site(scenario.site))
        self.tracker = FirespotTracker(scenario)
        self.stats = MissionStats()
        self.detections = DetectionWindows(self.tracker, window_s, self.stats)
        self.tankers = TankerMachine(scenario, self.fleet, actuator, sink, self.stats)
        self.scouts = ScoutMachine(scenario, self.fleet, self.tracker, self.tankers, policy, planner, actuator, sink,
                                   self.stats, seed=seed, reach_m=reach_m, during_service=during_service)
        self.tankers.on_reopen = lambda tk, ids: self.scouts.reopen(tk.scout, tk.task_id, ids)
        self.tankers.believed_out = self.believed_out
        self.started = False
        self.resume = None  # mission.resume.ResumeState: applied once the team is started

    # ------------------------------------------------------------------ what others read
    @property
    def t_s(self) -> float:
        return self.fleet.t_s

    @property
    def views(self):
        """The vehicles' mirrors by sysid (``mission.vehicle_state.VehicleState``)."""
        return self.fleet.views

    @property
    def tasks(self):
        """Every tanker task so far, in dispatch order (``mission.tankers.TankerTask``)."""
        return self.tankers.tasks

    @property
    def drop_log(self) -> list[dict]:
        return self.tankers.drop_log

    def mode_names(self) -> dict[int, str]:
        return {sid: v.mode for sid, v in sorted(self.fleet.views.items())}

    # ------------------------------------------------------------------ input
    def feed(self, sysid: int, msg, wall_t: float | None = None) -> None:
        """One vehicle message, in arrival order -- in lockstep the gate's deterministic order
        (mission.lockstep) -- (``wall_t``: when it arrived, for latency)."""
        mtype = msg.get_type()
        if mtype not in LOOP_MESSAGE_TYPES:
            return
        taken = time.perf_counter()
        arrived = taken if wall_t is None else wall_t
        if self.fleet.apply(sysid, msg) is None:
            self.stats.clock_jumps_dropped = self.fleet.clock_jumps_dropped
            return
        if mtype == "FIRE_DETECTION":
            self.detections.add(msg)
        for sid, status, since_t in self.fleet.link_changes():
            self._link_event(sid, status, since_t)
        if not self.started:
            self._maybe_start()
            return
        if mtype in _STEP_TYPES:
            self._flush_window()
            if sysid in self.scouts:
                self.scouts.step(sysid, arrived, taken)
            elif sysid in self.tankers:
                self.tankers.step(sysid)

    def _link_event(self, sysid: int, status: str, since_t: float) -> None:
        """A vehicle lost (silent or reporting a failure: no task goes to it, the policy does not
        count on it, its fires and open task go to the others) or back (taken in again)."""
        lost = status == "lost"
        reason = self.fleet.lost_reason.get(sysid) if lost else None
        self.stats.vehicles_lost += lost
        self.stats.vehicles_back += not lost
        self.stats.links_lost += lost and reason == "no heartbeat"
        self.sink(topics.KEY_LINK, {"t": self.t_s, "sysid": sysid, "kind": self.fleet.views[sysid].kind,
                                    "status": status, "since_t": since_t, "reason": reason})
        if not self.started:
            return
        if sysid in self.scouts:
            (self.scouts.on_lost(sysid, reason) if lost else self.scouts.on_back(sysid))
        elif sysid in self.tankers:
            (self.tankers.on_lost(sysid, reason) if lost else self.tankers.on_back(sysid))

    def _maybe_start(self) -> None:
        """Start once the scenario's whole team has been heard with a position."""
        ready = [v for v in self.fleet.views.values() if v.has_position and v.n_heartbeats > 0]
        scouts = sorted(v.sysid for v in ready if v.kind == "scout")
        tankers = sorted(v.sysid for v in ready if v.kind == "tanker")
        if len(scouts) < self.sc.scouts.count or len(tankers) < self.sc.tankers.count:
            return
        self.started = True
        self.scouts.start(scouts)
        self.tankers.start(tankers)
        self.detections.start(self.t_s)
        if self.resume is not None:
            self.resume.apply_after_start(self)

    def _flush_window(self) -> None:
        """Every ``window_s``: the window's detections to the tracker, with the poses of the
        scouts that looked (misses for tracks under them without a detection)."""
        if not self.detections.due(self.t_s):
            return
        for det, track_id in self.detections.flush(self.scouts.looking_poses()):
            self.scouts.note_found(track_id, det.scout_sysid)
        self.sink(topics.KEY_TRACKS, self.tracker.tracks_payload())

    def believed_out(self, track_id: int) -> bool:
        """The team has seen fire ``track_id`` go out: its track was removed on misses (a
        scout looked where it burned and saw nothing), not merged into another or dropped as too
        uncertain."""
        if self.tracker.track(track_id) is not None:
            return False
        return any(tid == track_id and why in ("missed", "out") for _, tid, why in self.tracker.removed)

    # ------------------------------------------------------------------ end
    def believed_done(self) -> bool:
        """The team's own view: every scout swept its whole chunk since the last fire it knew of
        died, no track is left and no tanker task is open."""
        if not self.started or self.tracker.tracks:
            return False
        if any(t.is_open for t in self.tankers.tasks):
            return False
        last_gone = max((t for t, _, _ in self.tracker.removed), default=0.0)
        return self.scouts.sweep.all_covered_since(last_gone)
