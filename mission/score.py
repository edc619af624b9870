"""The end-of-mission summary: the referee's truth and the ground station's own records.

Truth (``firefight/truth/**``) reaches this class and the recorder only; the mission core never
sees it. Figures (SUMMARY of :mod:`contracts.topics`):

* time to find all / extinguish all: the referee's ``all_found`` / ``all_out`` events;
* discounted reward: :func:`models.reward.discounted_reward` (the one definition, also the
  learning environment's and mission.analyze's) over the referee's ``ignite`` / ``out`` / ``drop``
  events: a retardant kill earns the spot's share of 100, discounted by ``gamma^t``; a natural
  burn-out earns nothing; spotted children split their parent's share (docs/PAPER.md);
* T_UB coverage: share of finished tanker tasks whose service time (dispatch to last drop) was
  within their T_UB;
* drop accuracy: share of the ground station's drops (release seen in telemetry) for which the
  referee reported a hit: its ``drop`` events name each live spot inside the footprint;
* decision latency p50/p99: the core's idle-event-to-command times.
"""

from __future__ import annotations

import threading

import numpy as np

from models.reward import RewardRule, truth_history
from models.reward import discounted_reward as reward_of

__all__ = ["Scorer", "drop_hit"]


def drop_hit(events, t_s: float) -> bool:
    """Did the referee's ``drop`` events (each names a spot a footprint hit) report a hit for a
    release at ``t_s``? Matched by time, one sim second either way."""
    return any(e.get("kind") == "drop" and e.get("spot_id") is not None and abs(float(e.get("t", -1e9)) - t_s) <= 1.0
               for e in events)


class Scorer:
    def __init__(self, scenario):
        self.sc = scenario
        self._lock = threading.Lock()
        self.fires: dict[int, dict] = {}  # spot id -> last truth entry
        self.first_seen: dict[int, float] = {}  # spot id -> time of the first snapshot that held it
        self.snapshots: list[tuple[float, list]] = []
        self.events: list[dict] = []
        self.t_found_all: float | None = None
        self.t_out_all: float | None = None
        self.n_alive: int | None = None
        self.n_truth = 0
        self.t_last = 0.0  # the referee's latest sim time

    def on_truth(self, key: str, obj: dict) -> None:
        with self._lock:
            self.n_truth += 1
            t = obj.get("t")
            if isinstance(t, (int, float)) and t > self.t_last:
                self.t_last = float(t)
            if key.endswith("/fires"):
                fires = obj.get("fires", [])
                for f in fires:
                    if isinstance(f, dict) and "id" in f:
                        self.fires.setdefault(f["id"], {}).update(f)
                        self.first_seen.setdefault(f["id"], float(obj.get("t", 0.0)))
                self.snapshots.append((float(obj.get("t", 0.0)), fires))
                del self.snapshots[:-400]
                self.n_alive = obj.get("n_alive", self.n_alive)
            elif key.endswith("/events"):
                self.events.append(obj)
                kind = obj.get("kind")
                if kind == "all_found" and self.t_found_all is None:
                    self.t_found_all = float(obj.get("t", 0.0))
                elif kind == "all_out" and self.t_out_all is None:
                    self.t_out_all = float(obj.get("t", 0.0))

    @property
    def all_out(self) -> bool:
        return self.t_out_all is not None

    def discounted_reward(self) -> float:
        """The run's reward so far (models.reward) from the truth received."""
        seen = sorted(((self.first_seen[sid], f) for sid, f in self.fires.items()), key=lambda x: x[0])
        return reward_of(truth_history(self.events, seen), RewardRule.from_scenario(self.sc))

    def _drop_hit(self, drop: dict) -> bool | None:
        """Did the referee see this drop's footprint hold a live spot? (its ``drop`` events name
        every spot a footprint hit; matched by time, one sim second either way)."""
        if not self.snapshots and not self.events:
            return None
        return drop_hit(self.events, float(drop["t"]))

    def summary(self, core, policy_name: str, seed: int, finished: bool, reason: str) -> dict:
        with self._lock:
            tasks = core.tasks
            done = [tk for tk in tasks if tk.status == "done" and tk.t_ub_s is not None and tk.last_drop_t]
            cover = [tk.last_drop_t - tk.dispatched_t <= tk.t_ub_s for tk in done]
            excess = [tk.last_drop_t - tk.dispatched_t - tk.t_ub_s for tk in done]
            hits = [self._drop_hit(d) for d in getattr(core, "drop_log", [])]
            hits = [h for h in hits if h is not None]
            lat = np.asarray(core.stats.latencies_ms, dtype=float)
            n_total = len(self.fires) if self.fires else None
            n_out = sum(1 for e in self.events if e.get("kind") == "out")
            return {
                "t": max(core.t_s, self.t_last), "scenario": self.sc.name, "policy": policy_name, "seed": int(seed),
                "time_to_find_all_s": self.t_found_all, "time_to_extinguish_all_s": self.t_out_all,
                "discounted_reward": self.discounted_reward(), "sorties": core.stats.sorties, "drops": core.stats.drops,
                "t_ub_coverage": (sum(cover) / len(cover)) if cover else None, "t_ub_sorties": len(cover),
                "service_minus_t_ub_median_s": float(np.median(excess)) if excess else None,
                "drop_accuracy": (sum(hits) / len(hits)) if hits else None,
                "decision_latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else None,
                "decision_latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
                "fires_total": n_total, "fires_out": n_out, "finished": bool(finished), "reason": reason,
                "decisions": core.stats.decisions, "explore": core.stats.explore, "exploit": core.stats.exploit,
                "detections": core.stats.detections, "truth_samples": self.n_truth,
                "vehicles_lost": core.stats.vehicles_lost, "vehicles_back": core.stats.vehicles_back,
                "reassignments": core.stats.reassignments,
                "stage_resends": core.stats.stage_resends, "takeoff_retries": core.stats.takeoff_retries,
                "scout_battery_swaps": core.stats.scout_battery_swaps,
                "clock_jumps_dropped": core.stats.clock_jumps_dropped,
                "drops_skipped": core.stats.drops_skipped,
            }
