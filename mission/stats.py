"""The mission loop's counters, read by the summary (``mission.score``) and the progress line."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["MissionStats"]


@dataclass
class MissionStats:
    decisions: int = 0
    explore: int = 0
    exploit: int = 0
    sorties: int = 0
    drops: int = 0
    latencies_ms: list = field(default_factory=list)  # per decision: telemetry arrival -> command sent (wall)
    queue_ms: list = field(default_factory=list)  # per decision: arrival -> the loop took the message (wall)
    detections: int = 0
    bad_detections: int = 0
    plan_failures: int = 0
    links_lost: int = 0
    vehicles_lost: int = 0  # "lost" events (silent or a reported failure)
    vehicles_back: int = 0
    reassignments: int = 0  # a lost scout's fire handed to another scout, or a task re-opened for re-planning
    sent_home: int = 0  # tankers sent home early (battery low, empty after a loss)
    stage_resends: int = 0  # staging targets sent again (the tanker was not on its way: target lost)
    takeoff_retries: int = 0  # vehicles started again (arm + take-off) after they stayed disarmed on the ground
    scout_battery_swaps: int = 0  # scouts sent home on a short battery that took off again with a new one
    clock_jumps_dropped: int = 0  # messages whose time_boot_ms jumped implausibly far (mission.vehicle_state)
    drops_skipped: int = 0  # planned drops not flown: every fire they were for was seen to go out (mission.tankers)
