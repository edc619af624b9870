"""Task allocation (Sec. V-B): greedy by availability and distance, with recruitment.

Idle tankers (available now) come first, nearest first; busy ones follow by the time they
become available, then distance. Each is asked for a waypoint list in turn; a tanker whose
list has zero points (TEB fails on the first point, no battery, no retardant, no bound) is
rejected with its reason and the next one is recruited (Sec. V-D: "recruits another closer
and/or faster robot").
"""

from __future__ import annotations

import math

import numpy as np

from planner.types import Allocation, PlannerConfig, TankerState
from planner.waypoints import build_waypoint_list

__all__ = ["allocate", "rank_tankers"]


def rank_tankers(anchor_m, tankers: list[TankerState], now_s: float = 0.0) -> list[TankerState]:
    """Greedy order: (busy?, available time if busy, distance to ``anchor_m``)."""
    a = np.asarray(anchor_m, dtype=float).reshape(2)

    def key(t: TankerState):
        busy = t.available_at_s > now_s
        return (busy, t.available_at_s if busy else 0.0, math.hypot(*(t.position_m - a)), t.id)

    return sorted(tankers, key=key)


def allocate(targets, tankers: list[TankerState], config: PlannerConfig | None = None, *, now_s: float = 0.0,
             first_id: int | None = None) -> Allocation:
    """Pick a tanker for these targets and its plan; ``tanker_id=None`` when nobody can serve.

    ``tried`` lists every rejected tanker as ``(id, reason)`` in the order asked.
    """
    cfg = config or PlannerConfig()
    targets = list(targets)
    if not targets or not tankers:
        return Allocation(None, None, ())
    anchor = next((t.position_m for t in targets if t.id == first_id), None)
    if anchor is None:
        anchor = np.mean([t.position_m for t in targets], axis=0)
    tried: list[tuple[int, str]] = []
    for tk in rank_tankers(anchor, tankers, now_s):
        if tk.loads_remaining <= 0:
            tried.append((tk.id, "capacity"))
            continue
        plan = build_waypoint_list(targets, tk, now_s=now_s, config=cfg, first_id=first_id)
        if plan.n_points > 0:
            return Allocation(tk.id, plan, tuple(tried))
        tried.append((tk.id, plan.cut_reason or "empty"))
    return Allocation(None, None, tuple(tried))
