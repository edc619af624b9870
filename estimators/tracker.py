"""Multi-target firespot tracker: gated GNN association, birth, merging, death, stable ids.

One cycle (:meth:`FirespotTracker.update`):

1. malformed detections are dropped and counted; a detection older than the tracker's time
   (out of sequence, e.g. it arrived after someone called :meth:`predict_to`) is used at the
   tracker's time if it is at most ``max_lag_s`` late (the fire moves centimetres in that time)
   and dropped and counted otherwise;
2. detections are processed as scans, one per (time, scout), in time order: all tracks are
   predicted to the scan time (vectorised EKF predict), candidate pairs are found with a cheap
   ground-distance pre-gate, then the exact gate is the Mahalanobis distance of the full 5-D
   innovation (angles, R, U, theta) against ``chi2(gate_probability, 5)``; detections are
   assigned one-to-one by global nearest neighbour (``scipy.optimize.linear_sum_assignment`` on
   ``d^2 + ln det S``) and the assigned tracks get a vectorised EKF update; every detection left
   over starts a tentative track (inverse model);
3. duplicate tracks (state difference within ``chi2(merge_probability, 5)`` of ``P_i + P_j``)
   are merged into the older id;
4. misses: a scout that looked (each scan's own pose; ``scout_poses`` for scouts without
   detections; :meth:`report_no_detection`) and did not detect a track adds the probability that
   the track lies inside its footprint to the track's misses;
   ``miss_limit_tentative`` / ``miss_limit_confirmed`` misses in a row remove it (the fire is
   out, or it was clutter); a track whose position std exceeds ``max_position_std_m`` is
   removed as useless;
5. all tracks are predicted to the cycle time ``t_s``.

With ``map_bounds_m`` (from the scenario's map) the map edge is a fire break, as in the world
model: a track whose mean reaches it stops there (:func:`estimators.process.batch_predict`).

A tentative track becomes confirmed after ``confirm_hits`` detections. Ids are never reused.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.special import ndtr
from scipy.stats import chi2

from contracts.scenario import EstimatorConfig, FireConfig, ScoutConfig
from models.camera import (
    DIM_Z,
    Detection,
    MeasurementNoise,
    footprint_radius_m,
    initial_state_from_detection,
    wrap_angle,
)

from .process import DIM_X, ProcessNoise, batch_predict, batch_velocity_and_jacobian, edge_time
from .track import Track, TrackContext

__all__ = ["TrackerConfig", "FirespotTracker", "batch_innovation", "batch_update"]

_BIG = 1e12


#: Defaults that a scenario can set live once, in the scenario schema; the rest are the tracker's own.
_EST, _SCOUT, _FIRE = EstimatorConfig(), ScoutConfig(), FireConfig()


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings. :meth:`from_scenario` reads the scenario; the rest are our defaults."""

    spread_scale_m_s: float = _FIRE.spread_scale_m_s
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)
    measurement_noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    gate_probability: float = _EST.gate_probability
    confirm_hits: int = _EST.confirm_hits
    max_position_std_m: float = _EST.max_position_std_m
    default_altitude_m: float = _SCOUT.altitude_m
    camera_half_angle_deg: float = _SCOUT.camera_half_angle_deg
    merge_probability: float = _EST.merge_probability
    miss_limit_tentative: int = _EST.miss_limit_tentative
    miss_limit_confirmed: int = _EST.miss_limit_confirmed
    intensity_time_constant_s: float = 30.0
    max_lag_s: float = _EST.max_lag_s
    map_bounds_m: tuple | None = None  # (width, height); None: an unbounded plane
    removed_history: int = 1000

    @classmethod
    def from_scenario(cls, scenario, **overrides) -> TrackerConfig:
        e, s = scenario.estimator, scenario.scouts
        kw = dict(
            spread_scale_m_s=scenario.fire.spread_scale_m_s, process_noise=ProcessNoise.from_scenario(scenario),
            measurement_noise=MeasurementNoise.from_scenario(scenario), gate_probability=e.gate_probability,
            confirm_hits=e.confirm_hits, max_position_std_m=e.max_position_std_m, default_altitude_m=s.altitude_m,
            camera_half_angle_deg=s.camera_half_angle_deg, map_bounds_m=(scenario.map.width_m, scenario.map.height_m),
            merge_probability=e.merge_probability, miss_limit_tentative=e.miss_limit_tentative,
            miss_limit_confirmed=e.miss_limit_confirmed, max_lag_s=e.max_lag_s,
        )
        kw.update(overrides)
        return cls(**kw)

    def footprint_radius_m(self, altitude_m: float) -> float:
        return footprint_radius_m(altitude_m, self.camera_half_angle_deg)


def batch_innovation(X, P, Z, poses, Rm):
    """Innovations ``y (K,5)``, covariances ``S (K,5,5)`` and Jacobians ``H (K,5,5)`` of K pairs."""
    dx = X[:, 0] - poses[:, 0]
    dy = X[:, 1] - poses[:, 1]
    pz = poses[:, 2]
    hx = np.column_stack([np.arctan2(dx, pz), np.arctan2(dy, pz), X[:, 2], X[:, 3], X[:, 4]])
    y = Z - hx
    y[:, (0, 1, 4)] = wrap_angle(y[:, (0, 1, 4)])
    H = np.broadcast_to(np.eye(DIM_Z), (len(X), DIM_Z, DIM_X)).copy()
    H[:, 0, 0] = pz / (pz * pz + dx * dx)
    H[:, 1, 1] = pz / (pz * pz + dy * dy)
    S = H @ P @ H.transpose(0, 2, 1) + Rm
    return y, S, H


def batch_update(X, P, y, S, H, Rm):
    """EKF update of K pairs (the same steps as filterpy's, Joseph-form covariance)."""
    SI = np.linalg.inv(S)
    PHT = P @ H.transpose(0, 2, 1)
    K = PHT @ SI
    Xn = X + (K @ y[:, :, None])[:, :, 0]
    I_KH = np.eye(DIM_X) - K @ H
    Pn = I_KH @ P @ I_KH.transpose(0, 2, 1) + K @ Rm @ K.transpose(0, 2, 1)
    return Xn, Pn


def _det_arrays(dets: list[Detection]):
    Z = np.array([[d.phi_x_rad, d.phi_y_rad, d.r_meas, d.u_meas, d.theta_meas_rad] for d in dets])
    poses = np.array([[d.scout_e_m, d.scout_n_m, d.scout_u_m] for d in dets])
    sd = np.array([[d.angle_std_rad, d.angle_std_rad, d.r_std, d.u_std, d.theta_std_rad] for d in dets])
    Rm = np.zeros((len(dets), DIM_Z, DIM_Z))
    idx = np.arange(DIM_Z)
    Rm[:, idx, idx] = sd**2
    return Z, poses, Rm


class FirespotTracker:
    """Tracks of moving firespots from camera detections; see the module docstring."""

    def __init__(self, scenario_or_config):
        cfg = scenario_or_config if isinstance(scenario_or_config, TrackerConfig) else \
            TrackerConfig.from_scenario(scenario_or_config)
        self.cfg = cfg
        self._ctx = TrackContext(0.0, cfg.spread_scale_m_s, cfg.process_noise, cfg.measurement_noise,
                                 cfg.default_altitude_m, cfg.map_bounds_m)
        self._tracks: list[Track] = []
        self._by_id: dict[int, Track] = {}
        self._X = np.zeros((0, DIM_X))
        self._P = np.zeros((0, DIM_X, DIM_X))
        self._next_id = 1
        self._gate = float(chi2.ppf(cfg.gate_probability, DIM_Z))
        self._merge_gate = float(chi2.ppf(cfg.merge_probability, DIM_X))
        self.removed: deque[tuple[float, int, str]] = deque(maxlen=cfg.removed_history)
        self.counters = {"detections": 0, "dropped_invalid": 0, "dropped_stale": 0, "late": 0,
                         "associated": 0,
                         "births": 0, "merges": 0, "removed": 0}

    # ------------------------------------------------------------------ queries
    @property
    def t_s(self) -> float:
        return self._ctx.t_s

    @property
    def tracks(self) -> list[Track]:
        """All live tracks, tentative and confirmed, oldest first."""
        return list(self._tracks)

    def confirmed_tracks(self) -> list[Track]:
        return [t for t in self._tracks if t.confirmed]

    def track(self, track_id: int) -> Track | None:
        return self._by_id.get(track_id)

    def tracks_payload(self) -> dict:
        """The TRACKS payload of mission/topics.py at the tracker's time."""
        V = []
        if self._tracks:
            V = batch_velocity_and_jacobian(self._X, self.cfg.spread_scale_m_s)[0]
            V[edge_time(self._X[:, :2], V, self.cfg.map_bounds_m) <= 0.0] = 0.0
        return {"t": float(self.t_s), "tracks": [t.to_dict(v) for t, v in zip(self._tracks, V)]}

    # ------------------------------------------------------------------ time
    def predict_to(self, t_s: float) -> None:
        """Predict every track to ``t_s`` (a no-op for times not after the tracker's time)."""
        dt = float(t_s) - self._ctx.t_s
        if dt <= 0.0:
            return
        if self._tracks:
            Xn, Pn = batch_predict(self._X, self._P, dt, self.cfg.spread_scale_m_s, self.cfg.process_noise,
                                   self.cfg.map_bounds_m)
            self._X[:] = Xn  # in place: the tracks' views see it
            self._P[:] = Pn
        self._ctx.t_s = float(t_s)
        self._ctx.epoch += 1

    # ------------------------------------------------------------------ cycle
    def update(self, t_s: float, detections, scout_poses=None) -> list[int | None]:
        """One tracker cycle; returns, per input detection, the id of its track (None if dropped).

        ``scout_poses``: the scouts that looked during this cycle, as ``{sysid: (e, n, u)}`` or a
        list of ``(e, n, u)``; tracks inside their footprints that got no detection count a miss.
        """
        out: list[int | None] = [None] * len(detections)
        good = []
        for i, d in enumerate(detections):
            self.counters["detections"] += 1
            if not isinstance(d, Detection) or d.problem() is not None:
                self.counters["dropped_invalid"] += 1
            elif d.t_s < self._ctx.t_s - self.cfg.max_lag_s:
                self.counters["dropped_stale"] += 1
            else:
                if d.t_s < self._ctx.t_s - 1e-9:
                    self.counters["late"] += 1
                good.append((i, d))
        touched: set[int] = set()
        looked: set[int] = set()
        good.sort(key=lambda p: (p[1].t_s, p[1].scout_sysid))
        for (_, sysid), scan in itertools.groupby(good, key=lambda p: (p[1].t_s, p[1].scout_sysid)):
            scan = list(scan)
            self.predict_to(scan[0][1].t_s)
            ids = self._process_scan([d for _, d in scan])
            for (i, _), tid in zip(scan, ids):
                out[i] = tid
            touched.update(ids)
            # the scan itself says where the scout looked: tracks there that it did not see missed
            pose = scan[0][1].scout_enu
            self._count_misses(pose, self.cfg.footprint_radius_m(pose[2]), set(ids))
            looked.add(sysid)
        self.predict_to(t_s)
        if touched:
            remap = self._merge_duplicates(touched)
            out = [remap.get(tid, tid) if tid is not None else None for tid in out]
            touched = {remap.get(tid, tid) for tid in touched}
        if scout_poses is not None:
            items = scout_poses.items() if isinstance(scout_poses, dict) else ((None, p) for p in scout_poses)
            for sysid, pose in items:
                if sysid not in looked:  # scouts with detections this cycle were counted per scan
                    self._count_misses(pose, self.cfg.footprint_radius_m(pose[2]), touched)
        self._drop_uncertain()
        return out

    def report_no_detection(self, t_s: float, scout_pose, footprint_radius_m: float | None = None) -> list[int]:
        """A scout at ``scout_pose = (e, n, u)`` looked at ``t_s`` and saw nothing: count misses.

        Returns the ids of the tracks this removed.
        """
        self.predict_to(t_s)
        radius = self.cfg.footprint_radius_m(scout_pose[2]) if footprint_radius_m is None else footprint_radius_m
        return self._count_misses(scout_pose, radius, set())

    def mark_out(self, track_id: int, reason: str = "out") -> bool:
        """Remove a track known to be out (e.g. confirmed extinguished). False if no such track."""
        if track_id not in self._by_id:
            return False
        self._remove({track_id}, reason)
        return True

    # ------------------------------------------------------------------ internals
    def _process_scan(self, dets: list[Detection]) -> list[int]:
        n, m = len(self._tracks), len(dets)
        Z, poses, Rm = _det_arrays(dets)
        assigned: dict[int, int] = {}  # detection index -> row
        if n:
            ii, jj = self._pregate(dets, poses)
            if len(ii):
                y, S, H = batch_innovation(self._X[ii], self._P[ii], Z[jj], poses[jj], Rm[jj])
                d2 = np.einsum("ki,ki->k", y, np.linalg.solve(S, y[:, :, None])[:, :, 0])
                ok = d2 <= self._gate
                if ok.any():
                    ii, jj, d2, S = ii[ok], jj[ok], d2[ok], S[ok]
                    rows = np.unique(ii)
                    cost = np.full((len(rows), m), _BIG)
                    cost[np.searchsorted(rows, ii), jj] = d2 + np.linalg.slogdet(S)[1]
                    r, c = linear_sum_assignment(cost)
                    for a, b in zip(r, c):
                        if cost[a, b] < _BIG:
                            assigned[int(b)] = int(rows[a])
        if assigned:
            self._apply_updates(dets, assigned, Z, poses, Rm)
        ids = [self._tracks[assigned[j]].id if j in assigned else None for j in range(m)]
        births = [j for j in range(m) if j not in assigned]
        for j in births:
            ids[j] = self._birth(dets[j])
        if births:
            self._rebuild()
        return ids

    def _pregate(self, dets, poses):
        """Candidate (track row, detection) pairs by ground distance: a superset of the exact gate."""
        G = np.array([d.ground_enu for d in dets])
        cphi = np.cos(np.array([[d.phi_x_rad, d.phi_y_rad] for d in dets]))
        sd = np.array([d.angle_std_rad for d in dets])
        g_var = ((poses[:, 2:3] / cphi**2) * sd[:, None]) ** 2
        t_var = self._P[:, 0, 0] + self._P[:, 1, 1]
        d2 = ((self._X[:, None, :2] - G[None, :, :]) ** 2).sum(-1)
        # |delta|^2 / trace(S) <= Mahalanobis; factor 4 covers the angle-vs-ground linearisation
        lim = 4.0 * self._gate * (t_var[:, None] + g_var.sum(1)[None, :]) + 1.0
        return np.nonzero(d2 <= lim)

    def _apply_updates(self, dets, assigned, Z, poses, Rm):
        jj = np.fromiter(assigned.keys(), dtype=int)
        ii = np.fromiter(assigned.values(), dtype=int)
        y, S, H = batch_innovation(self._X[ii], self._P[ii], Z[jj], poses[jj], Rm[jj])
        Xn, Pn = batch_update(self._X[ii], self._P[ii], y, S, H, Rm[jj])
        self._X[ii] = Xn
        self._P[ii] = Pn
        self._ctx.epoch += 1
        t = self._ctx.t_s
        tau = self.cfg.intensity_time_constant_s
        for j, i in zip(jj, ii):
            tr = self._tracks[i]
            tr.hits += 1
            tr.misses = 0
            w = max(1.0 - math.exp(-(t - tr.last_seen_t_s) / tau), 1.0 / tr.hits)
            tr.intensity_kw_m += w * (dets[j].intensity_kw_m - tr.intensity_kw_m)
            tr.last_seen_t_s = t
            if tr.hits >= self.cfg.confirm_hits:
                tr.confirmed = True
        self.counters["associated"] += len(jj)

    def _birth(self, det: Detection) -> int:
        x0, P0 = initial_state_from_detection(det)
        tr = Track(self._next_id, x0, P0, self._ctx, det.t_s, det.intensity_kw_m)
        tr.confirmed = self.cfg.confirm_hits <= 1
        self._next_id += 1
        self._tracks.append(tr)
        self._by_id[tr.id] = tr
        self.counters["births"] += 1
        return tr.id

    def _rebuild(self) -> None:
        """New stacked arrays after births/removals; re-point every track's views."""
        self._X = np.array([t.x for t in self._tracks], dtype=float).reshape(-1, DIM_X)
        self._P = np.array([t.P for t in self._tracks], dtype=float).reshape(-1, DIM_X, DIM_X)
        for i, t in enumerate(self._tracks):
            t.x, t.P = self._X[i], self._P[i]
        self._ctx.epoch += 1

    def _remove(self, ids: set[int], reason: str) -> None:
        for tid in ids:
            tr = self._by_id.pop(tid)
            tr._detach()
            self.removed.append((self._ctx.t_s, tid, reason))
            self.counters["removed"] += 1
        self._tracks = [t for t in self._tracks if t.id not in ids]
        self._rebuild()

    def _merge_duplicates(self, touched: set[int]) -> dict[int, int]:
        """Merge tracks statistically equal to a touched one into the older id; returns {gone: kept}."""
        remap: dict[int, int] = {}
        gone: set[int] = set()
        row = {t.id: i for i, t in enumerate(self._tracks)}
        for tid in sorted(touched):
            if tid in gone or tid not in row:
                continue
            i = row[tid]
            d = self._X - self._X[i]
            d[:, 4] = wrap_angle(d[:, 4])
            near = np.nonzero((d[:, :2] ** 2).sum(1) <= 4.0 * self._merge_gate * (
                self._P[:, 0, 0] + self._P[:, 1, 1] + self._P[i, 0, 0] + self._P[i, 1, 1]))[0]
            for j in near:
                other = self._tracks[j]
                if j == i or other.id in gone:
                    continue
                Sij = self._P[i] + self._P[j]
                if float(d[j] @ np.linalg.solve(Sij, d[j])) > self._merge_gate:
                    continue
                keep, drop = (self._tracks[i], other) if tid < other.id else (other, self._tracks[i])
                if np.trace(drop.P[:2, :2]) < np.trace(keep.P[:2, :2]):
                    keep.x[:], keep.P[:] = drop.x, drop.P
                keep.hits += drop.hits
                keep.confirmed = keep.confirmed or drop.confirmed or keep.hits >= self.cfg.confirm_hits
                keep.last_seen_t_s = max(keep.last_seen_t_s, drop.last_seen_t_s)
                gone.add(drop.id)
                remap[drop.id] = keep.id
                if drop.id == tid:
                    break
        if gone:
            self.counters["merges"] += len(gone)
            self._remove(gone, "merged")
            for k, v in list(remap.items()):  # chains a->b->c
                while v in remap:
                    v = remap[v]
                remap[k] = v
        return remap

    def _count_misses(self, pose, radius_m: float, touched: set[int]) -> list[int]:
        """A look from ``pose`` that did not detect a track adds P(track inside the footprint) to its
        misses (so tracks near the edge or very uncertain ones count less); too many -> removed."""
        if not self._tracks:
            return []
        a, b, c = self._P[:, 0, 0], self._P[:, 0, 1], self._P[:, 1, 1]
        pos_std = np.sqrt(0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b))
        dist = np.hypot(self._X[:, 0] - pose[0], self._X[:, 1] - pose[1])
        p_in = ndtr((radius_m - dist) / pos_std)
        dead = set()
        for i in np.nonzero(p_in > 0.05)[0]:
            tr = self._tracks[i]
            if tr.id in touched:
                continue
            tr.misses += float(p_in[i])
            limit = self.cfg.miss_limit_confirmed if tr.confirmed else self.cfg.miss_limit_tentative
            if tr.misses >= limit - 1e-9:
                dead.add(tr.id)
        if dead:
            self._remove(dead, "missed")
        return sorted(dead)

    def _drop_uncertain(self) -> None:
        if not self._tracks:
            return
        a, b, c = self._P[:, 0, 0], self._P[:, 0, 1], self._P[:, 1, 1]
        lam = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
        bad = np.nonzero(lam > self.cfg.max_position_std_m**2)[0]
        if len(bad):
            self._remove({self._tracks[i].id for i in bad}, "uncertain")
