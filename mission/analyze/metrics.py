"""Mission metrics recomputed from the raw log messages (never copied from the SUMMARY message).

Definitions (docs/ANALYSIS.md has the table):

* ``fires_total`` / ``fires_out``: distinct spot ids of ``ignite`` / ``out`` truth events.
* ``time_to_extinguish_all_s``: the ``all_out`` truth event, else the last ``out`` event when every
  ignited spot is out, else none (not all out when the log ends).
* ``time_to_find_all_s``: as the ground station's summary defines it (mission/score.py), the
  referee's ``all_found`` truth event (every live spot has been inside some scout's camera
  footprint, judged by the SITL camera at its frames). A log without that event (a referee-less
  or synthetic run) falls back to the recomputation below.
* ``time_to_find_all_recomputed_s``: the first time ``t`` at which every fire alive at ``t`` had
  been found, where a fire is *found* the first time it lies inside a scout's camera footprint
  (radius ``u_m * tan(camera_half_angle)`` -- the SITL camera's disc -- at the recorded vehicle
  states) or is matched by a confirmed track (:func:`match_gate_m`). Alive sets come from the
  exact ignite/out event times, fire positions from the nearest earlier truth snapshot moved on
  at its recorded velocity. It differs from the referee's figure by the state sampling (the
  referee sees every camera frame) and by counting confirmed tracks.
* ``discounted_reward``: :func:`models.reward.discounted_reward` (the one definition, also the
  learning environment's and the ground station's summary's) over the truth ``ignite`` / ``out`` /
  ``drop`` events: a retardant kill earns the spot's share of 100 (I0 over the initial spots' I0;
  spotted children split their parent's share) times ``gamma^t_out``; natural burn-out earns
  nothing (docs/PAPER.md). Spots seen only in snapshots (log started late) get a stand-in ignite.
* ``sorties``: distinct (tanker, task_id) dispatched, i.e. with any status past ``planned`` (the
  ground station counts a sortie per uploaded task); ``drops``: ``drop`` task messages.
  ``drop_accuracy``: as the ground station's summary defines it, the share of drops for which
  the referee reported a hit (a truth ``drop`` event naming a spot within 1 s of the release);
  None without truth events. ``drop_footprint_hit_fraction``: the share of drops whose footprint
  (drop length x width along the recorded heading, centred on the *recorded* release point) held
  a live fire -- fires from the last snapshot before the drop, moved on to the drop time. The
  two differ when the recorded release point lags the aircraft's real one (telemetry latency);
  ``drop_miss_median_m`` (release point to nearest live fire) shows by how much.
* ``t_ub_coverage``: share of ``done`` tasks whose service time (``service_time_s``, else
  ``t - dispatched_t``) is at most the ``t_ub_s`` predicted at dispatch.
* ``teb_ok_fraction``: share of dispatched points whose TEB value is within ``E = teb_radius_m^2``.
* ``decisions``: DECISION messages of the policy (``stage`` "choose" or absent), as the ground
  station's summary counts them; its latency percentiles are numpy's linear-interpolation
  percentiles of their ``latency_ms`` (idle event to command). ``planner_dispatches``: the
  ``stage == "dispatch"`` messages (the planner tasking a tanker), whose ``latency_ms`` is the
  planning time (``planning_latency_p50_ms``).
* Tracker: position RMSE of confirmed tracks against their matched truth fire, and the share of
  (sample, axis) errors inside the filter's own 3-sigma.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from contracts import topics
from contracts.scenario import FireConfig, MissionConfig
from mission.logread import RunLog
from models.camera import footprint_radius_m as camera_footprint_radius_m
from models.reward import RewardRule, discounted_reward, truth_history
from models.reward import discounted_reward_curve as reward_curve

__all__ = ["METRICS", "MetricSpec", "TruthIndex", "compute_metrics", "match_gate_m", "track_errors",
           "footprint_radius_m", "drop_table", "service_table", "discounted_reward_curve"]


@dataclass(frozen=True)
class MetricSpec:
    key: str
    label: str
    unit: str = ""


METRICS = [
    MetricSpec("end_t_s", "log ends at", "s"),
    MetricSpec("fires_total", "fires ignited"),
    MetricSpec("fires_out", "fires out"),
    MetricSpec("time_to_find_all_s", "time to find all fires", "s"),
    MetricSpec("time_to_find_all_recomputed_s", "time to find all fires (footprint/track recomputation)", "s"),
    MetricSpec("time_to_extinguish_all_s", "time to extinguish all fires", "s"),
    MetricSpec("discounted_reward", "discounted reward (of 100)"),
    MetricSpec("sorties", "sorties"),
    MetricSpec("drops", "drops"),
    MetricSpec("drop_accuracy", "drops that hit a fire (referee)", "fraction"),
    MetricSpec("drop_footprint_hit_fraction", "drops whose recorded footprint held a live fire", "fraction"),
    MetricSpec("drop_miss_median_m", "drop miss distance, median", "m"),
    MetricSpec("tasks_done", "tasks done"),
    MetricSpec("t_ub_coverage", "T_UB coverage (service <= T_UB)", "fraction"),
    MetricSpec("teb_ok_fraction", "TEB within E at dispatch", "fraction"),
    MetricSpec("decisions", "decisions"),
    MetricSpec("exploit_decisions", "exploit decisions"),
    MetricSpec("decision_latency_p50_ms", "decision latency p50", "ms"),
    MetricSpec("decision_latency_p99_ms", "decision latency p99", "ms"),
    MetricSpec("planner_dispatches", "planner dispatch decisions"),
    MetricSpec("planning_latency_p50_ms", "planning latency p50", "ms"),
    MetricSpec("track_rmse_m", "track position RMSE (confirmed, matched)", "m"),
    MetricSpec("track_3sigma_fraction", "track errors inside 3-sigma", "fraction"),
]


def _scenario_value(log: RunLog, table: str, name: str, default):
    sc = log.scenario
    return getattr(getattr(sc, table), name) if sc is not None else default


def footprint_radius_m(log: RunLog, u_m: float) -> float:
    half = _scenario_value(log, "scouts", "camera_half_angle_deg", 35.0)
    return camera_footprint_radius_m(u_m, half)


def match_gate_m(log: RunLog, cov_en_m2) -> float:
    """A track matches a truth fire within ``max(teb_radius_m, 3 sqrt(largest cov eigenvalue))``.

    ``teb_radius_m`` is the drop-zone radius the planner's TEB aims for, so a track this close is
    one a tanker could act on; the 3-sigma term accepts a track whose own uncertainty is larger.
    """
    c = np.asarray(cov_en_m2, dtype=float).reshape(2, 2)
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (c + c.T))))
    return max(_scenario_value(log, "mission", "teb_radius_m", 20.0), 3.0 * math.sqrt(max(lam, 0.0)))


class TruthIndex:
    """Truth fire positions at any time, from the TRUTH_FIRES snapshots and the event times."""

    def __init__(self, log: RunLog):
        self.snaps = log.topic(topics.TOPIC_TRUTH_FIRES)
        self.times = [t for t, _ in self.snaps]
        events = log.topic(topics.TOPIC_TRUTH_EVENTS)
        self.ignite_t: dict[int, float] = {}
        self.out_t: dict[int, float] = {}
        self.i0: dict[int, float] = {}
        self.all_out_t: float | None = None
        self.all_found_t: float | None = None
        self.drop_event_t: list[float] = []  # referee: a drop's footprint held this live spot
        self.has_events = bool(events)
        for t, e in events:
            kind, sid = e.get("kind"), e.get("spot_id")
            if kind == "drop" and sid is not None:
                self.drop_event_t.append(t)
            if kind == "ignite" and sid not in self.ignite_t:
                self.ignite_t[sid] = t
                self.i0[sid] = float(e.get("intensity_kw_m") or 0.0)
            elif kind == "out" and sid not in self.out_t:
                self.out_t[sid] = t
            elif kind == "all_out" and self.all_out_t is None:
                self.all_out_t = t
            elif kind == "all_found" and self.all_found_t is None:
                self.all_found_t = t
        first_seen: dict[int, tuple[float, dict]] = {}
        for t, snap in self.snaps:  # spots seen only in snapshots (log started late)
            for f in snap.get("fires", []):
                self.i0.setdefault(f["id"], float(f.get("initial_intensity_kw_m") or 0.0))
                first_seen.setdefault(f["id"], (t, f))
        #: the reward history (models.reward) of the run: the truth events, plus a stand-in ignite
        #: for every spot that only the snapshots show
        self.reward_history = truth_history((e for _, e in events), first_seen.values())

    def alive_at(self, t: float) -> set[int]:
        return {sid for sid, ti in self.ignite_t.items() if ti <= t and self.out_t.get(sid, math.inf) > t}

    def fires_at(self, t: float, dying_too: bool = False) -> dict[int, np.ndarray]:
        """Positions of the fires of the latest snapshot at or before ``t``, moved on to ``t``.

        ``dying_too`` keeps fires that go out exactly at ``t`` (a drop that puts a fire out hit it).
        """
        # A dying fire is looked up in the snapshot strictly before t: one taken at t may already
        # be without it (the referee's order of "drop" and "snapshot" within one instant is free).
        k = (bisect.bisect_left(self.times, t) if dying_too else bisect.bisect_right(self.times, t)) - 1
        if k < 0:
            return {}
        ts, snap = self.snaps[k]
        dt = t - ts
        return {f["id"]: np.array([f["e_m"] + f["ve_m_s"] * dt, f["n_m"] + f["vn_m_s"] * dt])
                for f in snap.get("fires", [])
                if self.out_t.get(f["id"], math.inf) > t or (dying_too and self.out_t[f["id"]] == t)}


def _nearest(fires: dict[int, np.ndarray], p: np.ndarray) -> tuple[int | None, float]:
    best, dist = None, math.inf
    for sid, q in fires.items():
        d = float(np.hypot(*(q - p)))
        if d < dist:
            best, dist = sid, d
    return best, dist


def track_errors(log: RunLog, truth: TruthIndex) -> list[dict]:
    """One row per (TRACKS message, confirmed track matched to a truth fire): error and 1-sigma."""
    rows = []
    for t, msg in log.topic(topics.TOPIC_TRACKS):
        fires = truth.fires_at(t)
        for tr in msg.get("tracks", []):
            if not tr.get("confirmed"):
                continue
            p = np.array([tr["e_m"], tr["n_m"]])
            sid, d = _nearest(fires, p)
            if sid is None or d > match_gate_m(log, tr["cov_en_m2"]):
                continue
            c = tr["cov_en_m2"]
            rows.append({"t": t, "track_id": tr["id"], "truth_id": sid, "err_e_m": float(p[0] - fires[sid][0]),
                         "err_n_m": float(p[1] - fires[sid][1]), "sigma_e_m": math.sqrt(max(c[0], 0.0)),
                         "sigma_n_m": math.sqrt(max(c[3], 0.0))})
    return rows


def _found_times(log: RunLog, truth: TruthIndex, errors: list[dict]) -> dict[int, float]:
    found: dict[int, float] = {}
    for row in errors:  # confirmed, matched tracks
        found.setdefault(row["truth_id"], row["t"])
    for recs in log.vehicle_states().values():
        for t, s in recs:
            if s.get("kind") != "scout":
                continue
            r = footprint_radius_m(log, float(s.get("u_m", 0.0)))
            p = np.array([s["e_m"], s["n_m"]])
            for sid, q in truth.fires_at(t).items():
                if float(np.hypot(*(q - p))) <= r and found.get(sid, math.inf) > t:
                    found[sid] = t
    return found


def time_to_find_all(truth: TruthIndex, found: dict[int, float]) -> float | None:
    candidates = sorted(set(found.values()) | set(truth.out_t.values()))
    for t in candidates:
        alive = truth.alive_at(t)
        if all(found.get(sid, math.inf) <= t for sid in alive) and truth.ignite_t:
            return t
    return None


def reward_rule(log: RunLog) -> RewardRule:
    if log.scenario is not None:
        return RewardRule.from_scenario(log.scenario)
    return RewardRule(MissionConfig().gamma_per_s, FireConfig().spotting_intensity_fraction)  # the schema's defaults


def discounted_reward_curve(log: RunLog, truth: TruthIndex) -> list[tuple[float, float]]:
    """Cumulative discounted reward after each reward impulse (a retardant kill): [(t, reward so far)]."""
    return reward_curve(truth.reward_history, reward_rule(log))


def _footprint_centre(task: dict) -> tuple[np.ndarray, float]:
    """Where the retardant landed: the recorded footprint centre and heading when the log has them
    (ground stations since the release-point fix), else the tanker's reported position at the drop."""
    fe, fn = task.get("footprint_e_m"), task.get("footprint_n_m")
    if isinstance(fe, (int, float)) and isinstance(fn, (int, float)):
        h = task.get("footprint_heading_deg", task.get("heading_deg"))
        return np.array([float(fe), float(fn)]), float(h or 0.0)
    return np.array([task["drop_e_m"], task["drop_n_m"]]), float(task.get("heading_deg") or 0.0)


def drop_table(log: RunLog, truth: TruthIndex) -> list[dict]:
    length = _scenario_value(log, "tankers", "drop_length_m", 120.0)
    width = _scenario_value(log, "tankers", "drop_width_m", 40.0)
    rows = []
    for t, task in log.tasks():
        if task.get("status") != "drop" or task.get("drop_e_m") is None:
            continue
        p, h_deg = _footprint_centre(task)
        h = math.radians(h_deg)
        fires = truth.fires_at(t, dying_too=True)
        hit = False
        for q in fires.values():
            d = q - p
            along = d[0] * math.sin(h) + d[1] * math.cos(h)
            across = d[0] * math.cos(h) - d[1] * math.sin(h)
            hit |= abs(along) <= length / 2 and abs(across) <= width / 2
        _, miss = _nearest(fires, p)
        referee = any(abs(te - t) <= 1.0 for te in truth.drop_event_t)
        rows.append({"t": t, "tanker": task["tanker"], "task_id": task["task_id"], "e_m": float(p[0]),
                     "n_m": float(p[1]), "heading_deg": h_deg, "hit": hit,
                     "referee_hit": referee, "miss_m": miss if math.isfinite(miss) else None})
    return rows


def service_table(log: RunLog) -> list[dict]:
    """Per done task: predicted T_UB, actual service time, TEB values at dispatch."""
    rows = []
    for t, task in log.tasks():
        if task.get("status") != "done":
            continue
        actual = task.get("service_time_s")
        if actual is None and task.get("dispatched_t") is not None:
            actual = t - task["dispatched_t"]
        rows.append({"t": t, "tanker": task["tanker"], "task_id": task["task_id"], "t_ub_s": task.get("t_ub_s"),
                     "service_time_s": actual, "teb": [p.get("teb") for p in task.get("points", [])]})
    return rows


def _dispatch_tebs(log: RunLog) -> list[float]:
    seen, tebs = set(), []
    for _, task in log.tasks():
        key = (task.get("tanker"), task.get("task_id"))
        if task.get("status") in ("uploaded", "flying") and key not in seen:
            seen.add(key)
            tebs += [float(p["teb"]) for p in task.get("points", []) if p.get("teb") is not None]
    return tebs


def _fraction(flags) -> float | None:
    flags = list(flags)
    return sum(flags) / len(flags) if flags else None


def compute_metrics(log: RunLog) -> dict:
    """All metrics of :data:`METRICS` (None where the log has nothing to compute them from)."""
    truth = TruthIndex(log)
    errors = track_errors(log, truth)
    m: dict = {"end_t_s": log.status.last_log_time_s}
    m["fires_total"] = len(truth.ignite_t) or len(truth.i0)
    m["fires_out"] = len(truth.out_t)
    m["time_to_find_all_recomputed_s"] = time_to_find_all(truth, _found_times(log, truth, errors))
    m["time_to_find_all_s"] = truth.all_found_t if truth.all_found_t is not None else m["time_to_find_all_recomputed_s"]
    if truth.all_out_t is not None:
        m["time_to_extinguish_all_s"] = truth.all_out_t
    elif truth.ignite_t and set(truth.ignite_t) <= set(truth.out_t):
        m["time_to_extinguish_all_s"] = max(truth.out_t.values())
    else:
        m["time_to_extinguish_all_s"] = None
    m["discounted_reward"] = discounted_reward(truth.reward_history, reward_rule(log))
    tasks = log.tasks()
    m["sorties"] = len({(x.get("tanker"), x.get("task_id")) for _, x in tasks if x.get("status") != "planned"})
    drops = drop_table(log, truth)
    m["drops"] = len(drops)
    m["drop_footprint_hit_fraction"] = _fraction(d["hit"] for d in drops)
    m["drop_accuracy"] = _fraction(d["referee_hit"] for d in drops) if truth.has_events else None
    misses = [d["miss_m"] for d in drops if d["miss_m"] is not None]
    m["drop_miss_median_m"] = float(np.median(misses)) if misses else None
    service = [r for r in service_table(log) if r["t_ub_s"] is not None and r["service_time_s"] is not None]
    m["tasks_done"] = len(service)
    m["t_ub_coverage"] = _fraction(r["service_time_s"] <= r["t_ub_s"] for r in service)
    e_max = _scenario_value(log, "mission", "teb_radius_m", 20.0) ** 2
    m["teb_ok_fraction"] = _fraction(v <= e_max for v in _dispatch_tebs(log))
    all_dec = [d for _, d in log.topic(topics.TOPIC_DECISION)]
    decisions = [d for d in all_dec if d.get("stage", "choose") != "dispatch"]
    m["decisions"] = len(decisions)
    m["exploit_decisions"] = sum(d.get("action") == "exploit" for d in decisions)
    lat = [float(d["latency_ms"]) for d in decisions if d.get("latency_ms") is not None]
    m["decision_latency_p50_ms"] = float(np.percentile(lat, 50)) if lat else None
    m["decision_latency_p99_ms"] = float(np.percentile(lat, 99)) if lat else None
    plan = [float(d["latency_ms"]) for d in all_dec if d.get("stage") == "dispatch" and d.get("latency_ms") is not None]
    m["planner_dispatches"] = sum(d.get("stage") == "dispatch" for d in all_dec)
    m["planning_latency_p50_ms"] = float(np.percentile(plan, 50)) if plan else None
    if errors:
        sq = [r["err_e_m"] ** 2 + r["err_n_m"] ** 2 for r in errors]
        m["track_rmse_m"] = math.sqrt(sum(sq) / len(sq))
        inside = [abs(r[f"err_{a}_m"]) <= 3 * r[f"sigma_{a}_m"] for r in errors for a in ("e", "n")]
        m["track_3sigma_fraction"] = _fraction(inside)
    else:
        m["track_rmse_m"] = m["track_3sigma_fraction"] = None
    return m
