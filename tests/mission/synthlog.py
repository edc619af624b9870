"""A synthetic but physically consistent mission log: a test fixture (tests/mission, and the analysis benchmark).

Not part of the product: it is a third, scripted mission simulator, so it lives with the tests
(``from synthlog import write_synthetic_run`` in tests/mission; ``benchmarks/bench_analyze.py``
loads it from this path).

The fire truth is a real :class:`models.world.FireWorld` (real spread, growth, retardant drops); the
team is a scripted kinematic stand-in for the ground station: scouts sweep a lawnmower pattern
and detect any live fire inside their camera footprint (``altitude * tan(half_angle)``) with the
scenario's detection probability; a per-fire constant-velocity Kalman filter turns the noisy
detections into tracks with real covariances; idle tankers are sent to the oldest live
confirmed track, fly straight at cruise speed re-aiming at the track estimate, and drop there
(``FireWorld.apply_drop``), reloading at the airbase when empty.

What is *not* real, and why that is fine here: association is by truth id (no clutter), the
dispatcher reads truth to know whether a fire is still alive, and the aircraft are points.
This module exists so the log *reader and analysis* can be tested against a log whose truth is
known independently (the world object is returned); the recorder and the mission logic are
tested elsewhere (tests/mission). Every payload follows contracts/topics.py exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contracts import topics
from contracts.scenario import Scenario, load_scenario, scenario_to_toml
from mission.recorder import Recorder
from models.geo import LocalFrame
from models.world import DropFootprint, FireWorld

__all__ = ["SynthResult", "write_synthetic_run"]

_COPTER_MODES = {"AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6}
_PLANE_MODES = {"AUTO": 10, "RTL": 11, "LOITER": 12, "GUIDED": 15}


@dataclass
class _Track:
    id: int
    truth_id: int
    x: np.ndarray  # e, n, ve, vn
    P: np.ndarray
    t: float
    hits: int = 0
    last_seen_t: float = 0.0
    out_t: float | None = None


@dataclass
class _Vehicle:
    sysid: int
    kind: str
    pos: np.ndarray
    speed_m_s: float
    mode: str = "AUTO"
    heading_deg: float = 0.0
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # scouts
    route: list = field(default_factory=list)
    wp: int = 0
    observe_until: float = -1.0
    observe_track: int | None = None
    # tankers
    loads: int = 0
    task: dict | None = None
    reload_until: float = -1.0
    task_counter: int = 0


@dataclass
class SynthResult:
    run_dir: Path
    mcap_path: Path
    scenario: Scenario
    world: FireWorld
    end_t_s: float
    dispatches: int
    drops: int
    policy: str


def _kf_predict(x, P, dt, q):
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    G = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
    return F @ x, F @ P @ F.T + q * G @ G.T


def _kf_update(x, P, z, r2):
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 1] = 1.0
    S = H @ P @ H.T + r2 * np.eye(2)
    K = P @ H.T @ np.linalg.inv(S)
    x = x + K @ (z - H @ x)
    P = (np.eye(4) - K @ H) @ P
    return x, 0.5 * (P + P.T)


def _lawnmower(sc: Scenario, k: int, n: int, r_fp: float) -> list[np.ndarray]:
    w, h = sc.map.width_m, sc.map.height_m
    x0, x1 = w * k / n + r_fp * 0.8, w * (k + 1) / n - r_fp * 0.8
    rows = np.arange(r_fp * 0.8, h, 1.6 * r_fp)
    pts = []
    for i, y in enumerate(rows):
        a, b = (x0, x1) if i % 2 == 0 else (x1, x0)
        pts += [np.array([a, y]), np.array([b, y])]
    return pts


class _Sim:
    """The scripted team; :meth:`step` advances everything by ``dt`` and writes the log."""

    def __init__(self, sc: Scenario, out: Recorder, seed: int, policy: str, state_rate_hz: float,
                 mavlink_rate_hz: float):
        self.sc, self.out, self.policy = sc, out, policy
        self.rng = np.random.default_rng([seed, 77])
        self.world = FireWorld(sc, seed=seed)
        self.frame = LocalFrame.from_site(sc.site)
        self.r_fp = sc.scouts.altitude_m * math.tan(math.radians(sc.scouts.camera_half_angle_deg))
        self.meas_sigma_m = max(1.0, 2.0 * sc.scouts.altitude_m * sc.scouts.angle_noise_rad)
        self.state_dt = 1.0 / state_rate_hz
        self.mav_dt = 1.0 / mavlink_rate_hz if mavlink_rate_hz > 0 else math.inf
        self.tracks: dict[int, _Track] = {}
        self.next_track_id = 1
        self.dispatches = self.drops = 0
        self.vehicles: list[_Vehicle] = []
        ns = sc.scouts.count
        for k in range(ns):
            v = _Vehicle(k + 1, "scout", np.array([sc.map.width_m * (k + 0.5) / ns, 0.0, sc.scouts.altitude_m]),
                         sc.scouts.cruise_speed_m_s)
            v.route = _lawnmower(sc, k, ns, self.r_fp)
            self.vehicles.append(v)
        for j in range(sc.tankers.count):
            base = np.array([sc.site.airbase_e_m + 30.0 * j, sc.site.airbase_n_m, sc.tankers.altitude_m])
            self.vehicles.append(_Vehicle(ns + j + 1, "tanker", base, sc.tankers.cruise_speed_m_s, mode="LOITER",
                                          loads=sc.tankers.capacity_drops))
        self._mav = None
        if math.isfinite(self.mav_dt):
            from pymavlink.dialects.v20 import common as mavlink2

            self._mav = {v.sysid: mavlink2.MAVLink(None, srcSystem=v.sysid, srcComponent=1) for v in self.vehicles}
        self.next_state_t = self.next_tracks_t = self.next_truth_t = self.next_mav_t = 0.0
        self.n_events_written = 0
        self.t = 0.0

    # ---------------------------------------------------------------- sensing and tracking
    def _sense(self, t: float, dt: float) -> None:
        sc = self.sc
        ids, xy = self.world.positions()
        for tr in self.tracks.values():
            tr.x, tr.P = _kf_predict(tr.x, tr.P, dt, sc.estimator.q_pos_m2_s)
            tr.t = t
        for v in self.vehicles:
            if v.kind != "scout":
                continue
            for sid, q in zip(ids, xy):
                if np.hypot(*(q - v.pos[:2])) > self.r_fp or self.rng.random() > sc.scouts.detection_probability:
                    continue
                z = q + self.rng.normal(0.0, self.meas_sigma_m, 2)
                tr = next((x for x in self.tracks.values() if x.truth_id == sid), None)
                if tr is None:
                    x0 = np.array([z[0], z[1], 0.0, 0.0])
                    P0 = np.diag([self.meas_sigma_m**2] * 2 + [1.0, 1.0])
                    tr = _Track(self.next_track_id, int(sid), x0, P0, t)
                    self.next_track_id += 1
                    self.tracks[tr.id] = tr
                else:
                    tr.x, tr.P = _kf_update(tr.x, tr.P, z, self.meas_sigma_m**2)
                tr.hits += 1
                tr.last_seen_t = t
        alive = set(int(i) for i in ids)
        for tr in list(self.tracks.values()):
            if tr.truth_id not in alive:
                tr.out_t = t if tr.out_t is None else tr.out_t
                if t - tr.out_t > 5.0:  # scouts report it cold; the track is dropped
                    del self.tracks[tr.id]

    def _confirmed(self) -> list[_Track]:
        return [tr for tr in self.tracks.values() if tr.hits >= self.sc.estimator.confirm_hits and tr.out_t is None]

    # ---------------------------------------------------------------- decisions and tasks
    def _decide_scouts(self, t: float) -> None:
        for v in (x for x in self.vehicles if x.kind == "scout"):
            if v.observe_track is not None and t >= v.observe_until:
                v.observe_track, v.mode = None, "AUTO"
                self._decision(t, v, "explore", None, None, None)
            if v.observe_track is None:
                fresh = [tr for tr in self._confirmed() if tr.hits == self.sc.estimator.confirm_hits
                         and np.hypot(*(tr.x[:2] - v.pos[:2])) <= self.r_fp * 1.5]
                if fresh:
                    tr = fresh[0]
                    tr.hits += 1  # so the same confirmation does not trigger twice
                    v.observe_track, v.observe_until, v.mode = tr.id, t + self.sc.scouts.observe_time_s, "GUIDED"
                    tanker = next((x for x in self.vehicles if x.kind == "tanker" and x.task is None), None)
                    self._decision(t, v, "exploit", tr, tanker, self._bound(tanker, tr) if tanker else None)

    def _bound(self, tanker: _Vehicle, tr: _Track) -> tuple[float, list[float], float]:
        """(T_UB, TEB per point, guarantee): conservative intercept time and predicted position cov."""
        d = float(np.hypot(*(tr.x[:2] - tanker.pos[:2])))
        speed_q = float(np.hypot(*tr.x[2:])) + 3.0 * math.sqrt(max(tr.P[2, 2] + tr.P[3, 3], 0.0))
        t_ub = d / max(tanker.speed_m_s - speed_q, 1.0) * 1.05 + 2.0
        _, P = _kf_predict(tr.x, tr.P, t_ub, self.sc.estimator.q_pos_m2_s)
        return t_ub, [float(P[0, 0] + P[1, 1])], 1.0 - self.sc.mission.alpha

    def _decision(self, t, scout, action, tr, tanker, bound) -> None:
        n_opt = len(self._confirmed()) + 1
        q = None
        if self.policy == "qnet":
            q = [float(x) for x in self.rng.normal(0.0, 1.0, n_opt)]
        self.out.write(topics.TOPIC_DECISION, {
            "t": t, "scout": scout.sysid, "action": action, "track_id": tr.id if tr else None,
            "policy": self.policy, "q_values": q, "n_options": n_opt,
            "tanker": tanker.sysid if tanker else None, "t_ub_s": bound[0] if bound else None,
            "teb": bound[1] if bound else [], "guarantee": bound[2] if bound else None,
            "n_points": 1 if bound else 0, "cut_reason": None if bound or action == "explore" else "no idle tanker",
            "latency_ms": float(self.rng.lognormal(math.log(3.0), 0.5)),
        })

    def _dispatch(self, t: float) -> None:
        taken = {v.task["track_id"] for v in self.vehicles if v.kind == "tanker" and v.task}
        for v in (x for x in self.vehicles if x.kind == "tanker" and x.task is None and t >= x.reload_until):
            cands = [tr for tr in self._confirmed() if tr.id not in taken]
            if self.policy == "nearest":
                cands.sort(key=lambda tr: float(np.hypot(*(tr.x[:2] - v.pos[:2]))))
            if not cands or v.loads == 0:
                continue
            tr = cands[0]
            taken.add(tr.id)
            t_ub, teb, g = self._bound(v, tr)
            v.task_counter += 1
            self.dispatches += 1
            v.task = {"task_id": v.task_counter, "track_id": tr.id, "t_ub_s": t_ub, "teb": teb, "guarantee": g,
                      "dispatched_t": t}
            for status in ("planned", "uploaded", "flying"):
                self._task(t, v, status)
            v.mode = "GUIDED"

    def _task(self, t: float, v: _Vehicle, status: str, **extra) -> None:
        task = v.task
        tr = self.tracks.get(task["track_id"])
        pt = tr.x[:2] if tr is not None else v.pos[:2]
        self.out.write(topics.topic_tasks(v.sysid), {
            "t": t, "tanker": v.sysid, "task_id": task["task_id"], "status": status,
            "points": [{"e_m": float(pt[0]), "n_m": float(pt[1]), "track_ids": [task["track_id"]],
                        "arrival_bound_s": task["t_ub_s"], "teb": task["teb"][0]}],
            "t_ub_s": task["t_ub_s"], "guarantee": task["guarantee"], "dispatched_t": task["dispatched_t"], **extra,
        })

    # ---------------------------------------------------------------- motion
    def _fly(self, v: _Vehicle, target: np.ndarray, dt: float) -> bool:
        d = target - v.pos[:2]
        dist = float(np.hypot(*d))
        step = v.speed_m_s * dt
        if dist < 1e-9:
            v.vel[:] = 0.0
            return True
        u = d / dist
        v.heading_deg = math.degrees(math.atan2(u[0], u[1])) % 360.0
        v.vel[:2] = u * v.speed_m_s
        v.pos[:2] = target if dist <= step else v.pos[:2] + u * step
        return dist <= step

    def _move(self, t: float, dt: float) -> None:
        sc = self.sc
        for v in self.vehicles:
            if v.kind == "scout":
                tr = self.tracks.get(v.observe_track) if v.observe_track is not None else None
                if tr is not None:
                    self._fly(v, tr.x[:2].copy(), dt)
                elif self._fly(v, v.route[v.wp], dt):
                    v.wp = (v.wp + 1) % len(v.route)
                continue
            if v.task is not None:
                tr = self.tracks.get(v.task["track_id"])
                if tr is None:  # the fire went out before the tanker got there
                    self._task(t, v, "aborted")
                    v.task, v.mode = None, "LOITER"
                    continue
                if self._fly(v, tr.x[:2].copy(), dt):
                    self._drop(t, v, tr)
            elif v.loads == 0 and t >= v.reload_until:
                base = np.array([sc.site.airbase_e_m, sc.site.airbase_n_m])
                v.mode = "RTL"
                if self._fly(v, base, dt):
                    v.loads, v.reload_until, v.mode = sc.tankers.capacity_drops, t + sc.tankers.reload_time_s, "LOITER"
            else:
                v.vel[:] = 0.0

    def _drop(self, t: float, v: _Vehicle, tr: _Track) -> None:
        tk = self.sc.tankers
        fp = DropFootprint(float(v.pos[0]), float(v.pos[1]), math.radians(v.heading_deg), tk.drop_length_m,
                           tk.drop_width_m)
        self.world.apply_drop(fp)
        self.drops += 1
        v.loads -= 1
        self._task(t, v, "drop", drop_e_m=float(v.pos[0]), drop_n_m=float(v.pos[1]), heading_deg=v.heading_deg)
        self._task(t, v, "done", service_time_s=t - v.task["dispatched_t"])
        v.task, v.mode = None, "LOITER"
        v.reload_until = t + 20.0  # go-around before the next run-in

    # ---------------------------------------------------------------- publishing
    def _publish(self, t: float) -> None:
        for e in self.world.events[self.n_events_written:]:
            self.out.write(topics.TOPIC_TRUTH_EVENTS, {"t": e.t_s, "kind": e.kind, "spot_id": e.spot_id,
                                                          "detail": e.detail, "intensity_kw_m": e.intensity_kw_m})
        self.n_events_written = len(self.world.events)
        if t >= self.next_state_t:
            self.next_state_t += self.state_dt
            for v in self.vehicles:
                self._state(t, v)
        while t >= self.next_mav_t:  # a rate above the step rate gives several packets per step
            self.next_mav_t += self.mav_dt
            for v in self.vehicles:
                self._mavlink(t, v)
        if t >= self.next_tracks_t:
            self.next_tracks_t += 1.0
            self.out.write(topics.TOPIC_TRACKS, {"t": t, "tracks": [self._track_payload(tr) for tr in
                                                                       self.tracks.values()]})
        if t >= self.next_truth_t:
            self.next_truth_t += 1.0
            snap = self.world.snapshot()
            self.out.write(topics.TOPIC_TRUTH_FIRES, {
                "t": t, "n_alive": len(snap.spots), "n_born": snap.n_born, "n_out": snap.n_out,
                "fires": [{"id": s.id, "e_m": s.x_m, "n_m": s.y_m, "ve_m_s": s.vx_m_s, "vn_m_s": s.vy_m_s,
                           "intensity_kw_m": s.intensity_kw_m, "initial_intensity_kw_m": s.initial_intensity_kw_m,
                           "r": s.r, "u": s.u, "theta_rad": s.theta_rad, "parent": s.parent} for s in snap.spots]})

    def _track_payload(self, tr: _Track) -> dict:
        sp = self.world.spot(tr.truth_id)
        return {"id": tr.id, "e_m": float(tr.x[0]), "n_m": float(tr.x[1]), "ve_m_s": float(tr.x[2]),
                "vn_m_s": float(tr.x[3]), "cov_en_m2": [float(c) for c in tr.P[:2, :2].ravel()],
                "r": sp.r, "u": sp.u, "theta_rad": sp.theta_rad,
                "intensity_kw_m": float(max(sp.intensity_kw_m * (1 + 0.05 * self.rng.normal()), 0.0)),
                "confirmed": tr.hits >= self.sc.estimator.confirm_hits, "hits": tr.hits,
                "last_seen_t": tr.last_seen_t}

    def _state(self, t: float, v: _Vehicle) -> None:
        lat, lon, alt = self.frame.to_latlon(*v.pos)
        modes = _COPTER_MODES if v.kind == "scout" else _PLANE_MODES
        state = {
            "t": t, "sysid": v.sysid, "kind": v.kind, "mode": v.mode, "custom_mode": modes[v.mode], "armed": True,
            "lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt, "e_m": float(v.pos[0]), "n_m": float(v.pos[1]),
            "u_m": float(v.pos[2]), "ve_m_s": float(v.vel[0]), "vn_m_s": float(v.vel[1]), "vu_m_s": 0.0,
            "heading_deg": v.heading_deg, "battery_pct": max(0.0, 100.0 - 100.0 * t / self.sc.scouts.battery_s),
            "mission_seq": 0, "mission_count": 0, "landed": False, "link_ok": True}
        self.out.write(topics.topic_vehicle_state(v.sysid), state)
        self.out.write_location(state)

    def _mavlink(self, t: float, v: _Vehicle) -> None:
        if self._mav is None:
            return
        lat, lon, alt = self.frame.to_latlon(*v.pos)
        mav = self._mav[v.sysid]
        msg = mav.global_position_int_encode(int(t * 1000), int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                             int(v.pos[2] * 1000), int(v.vel[1] * 100), int(v.vel[0] * 100), 0,
                                             int(v.heading_deg * 100))
        self.out.write_mavlink("in", v.sysid, msg, msg.pack(mav), t)

    def step(self, t: float, dt: float) -> None:
        self.world.advance_to(t)
        self._move(t, dt)
        self._sense(t, dt)
        self._decide_scouts(t)
        self._dispatch(t)
        self._publish(t)
        self.t = t


def write_synthetic_run(log_dir: str | Path, scenario: str | Scenario = "test", seed: int | None = None,
                        policy: str = "myopic", duration_s: float | None = None, dt_s: float = 0.5,
                        state_rate_hz: float = 2.0, mavlink_rate_hz: float = 0.0,
                        chunk_size: int = 64 * 1024, run_id: str | None = None,
                        stop_when_out: bool = True) -> SynthResult:
    """Fly the scripted team and write ``log_dir/<run-id>/{<run-id>.mcap, scenario.toml}``.

    The mission ends when every fire is out (plus a few seconds of tail) or at ``duration_s``
    (default: the scenario's ``max_sim_time_s``); with ``stop_when_out=False`` it always runs to
    ``duration_s`` (the benchmark's fixed-length log). ``policy`` is recorded in decisions; "nearest"
    also changes the dispatch order (nearest track instead of oldest).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    seed = sc.seed if seed is None else int(seed)
    run_id = run_id or f"{sc.name}-{policy}-s{seed}"
    run_dir = Path(log_dir) / run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "scenario.toml").write_text(scenario_to_toml(sc))
    mcap_path = run_dir / f"{run_id}.mcap"
    # Chunks close by size only (no wall-clock flush), so the file is the same on every run.
    out = Recorder(mcap_path, chunk_size=chunk_size, flush_interval_s=float("inf"))
    sim = _Sim(sc, out, seed, policy, state_rate_hz, mavlink_rate_hz)
    t_end = sc.mission.max_sim_time_s if duration_s is None else duration_s
    for v in sim.vehicles:
        if v.kind == "scout":
            sim._decision(0.0, v, "explore", None, None, None)
    k, tail_until, all_out_t = 0, math.inf, None
    while True:
        t = k * dt_s
        sim.step(t, dt_s)
        if sim.world.all_out() and all_out_t is None:
            all_out_t = max((e.t_s for e in sim.world.events if e.kind == "out"), default=t)
            out.write(topics.TOPIC_TRUTH_EVENTS, {"t": all_out_t, "kind": "all_out", "spot_id": -1, "detail": "",
                                                  "intensity_kw_m": 0.0})
            tail_until = t + 5.0 if stop_when_out else math.inf
        if t >= t_end or t >= tail_until:
            break
        k += 1
    out.write(topics.TOPIC_SUMMARY, {
        "t": sim.t, "scenario": sc.name, "policy": policy, "seed": seed, "time_to_find_all_s": None,
        "time_to_extinguish_all_s": all_out_t, "discounted_reward": None,
        "sorties": sim.dispatches, "drops": sim.drops, "t_ub_coverage": None, "drop_accuracy": None,
        "decision_latency_p50_ms": None, "decision_latency_p99_ms": None, "fires_total": sim.world.n_born,
        "fires_out": sim.world.n_out, "finished": sim.world.all_out(),
        "reason": "all fires out" if sim.world.all_out() else "time limit"})
    out.close()
    return SynthResult(run_dir, mcap_path, sc, sim.world, sim.t, sim.dispatches, sim.drops, policy)
