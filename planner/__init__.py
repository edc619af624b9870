"""Low-level planner (paper Sec. V-B to V-D, Appendix B-C): pure functions over plain data.

TEB (``planner.teb``), service-time bounds T_UB for cases 1-3 with the escape condition and
the battery clamp (``planner.bounds``), the reachable polygon (``planner.scanning``), Dubins
paths (``planner.dubins``), Steiner zones and tour order (``planner.zones``), the waypoint-list
loop (``planner.waypoints``) and greedy allocation with recruitment (``planner.allocation``).
See docs/PLANNER.md.
"""

from planner.allocation import allocate
from planner.bounds import guarantee_probability, service_time_bound
from planner.types import (
    Allocation,
    DropPoint,
    LinearGaussianTarget,
    PlannerConfig,
    PlannerTarget,
    TankerState,
    WaypointPlan,
)
from planner.waypoints import build_waypoint_list

__all__ = [
    "PlannerTarget",
    "LinearGaussianTarget",
    "TankerState",
    "PlannerConfig",
    "DropPoint",
    "WaypointPlan",
    "Allocation",
    "build_waypoint_list",
    "allocate",
    "service_time_bound",
    "guarantee_probability",
]
