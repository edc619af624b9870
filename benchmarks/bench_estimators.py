"""Estimators benchmark: EKF update cost per track and a tracker cycle with 10 / 100 / 500 tracks.

Baseline, measured in the same run: one filterpy EKF (estimators.FirespotEKF) per track, updated
in a Python loop, each detection gated against every filter (the naive tracker).
"""

from __future__ import annotations

import copy
import math
import statistics
import time

import numpy as np

from contracts.scenario import load_scenario
from estimators import FirespotEKF, FirespotTracker, TrackerConfig, simulate_detection
from estimators.tracker import _det_arrays, batch_innovation, batch_update
from models.camera import measure, measurement_jacobian, measurement_residual
from models.world import SpotTruth

__all__ = ["run"]

SC = load_scenario("paper")
CFG = TrackerConfig.from_scenario(SC)
NOISE = CFG.measurement_noise
N_SCOUTS = 3  # each cycle: 3 scouts, each reporting every fire in its camera footprint
SPACING_M = 40.0  # fire grid: ~3.5 fires per footprint at 60 m
CYCLE_S = 0.1  # 10 Hz


def _median_s(fn, reps: int) -> float:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def _fires(n: int) -> list[SpotTruth]:
    side = math.ceil(math.sqrt(n))
    rng = np.random.default_rng(n)
    out = []
    for k in range(n):
        x, y = 50.0 + SPACING_M * (k % side), 50.0 + SPACING_M * (k // side)
        out.append(SpotTruth(k, x, y, 0, 0, 800.0, 800.0, float(rng.uniform(3, 9)), float(rng.uniform(2, 8)),
                             float(rng.uniform(-3, 3)), 0.0, -1, 0))
    return out


def _move(s: SpotTruth, t: float) -> SpotTruth:
    from models.fire import spread_velocity

    v = spread_velocity(s.r, s.u, s.theta_rad, SC.fire.spread_scale_m_s)
    return SpotTruth(s.id, s.x_m + v[0] * t, s.y_m + v[1] * t, v[0], v[1], 800.0, 800.0, s.r, s.u, s.theta_rad,
                     0.0, -1, 0)


def _cycle_detections(fires, t, rng):
    """3 scouts over random fires, each reporting every fire in its footprint (detection probability 1)."""
    xy = np.array([[f.x_m, f.y_m] for f in fires])
    dets = []
    for sc in range(N_SCOUTS):
        centre = xy[rng.integers(len(fires))] + rng.normal(0, 5, 2)
        pose = (centre[0], centre[1], SC.scouts.altitude_m)
        near = np.nonzero(((xy - centre) ** 2).sum(1) <= CFG.footprint_radius_m(pose[2]) ** 2)[0]
        dets += [simulate_detection(_move(fires[i], t), pose, rng, NOISE, t_s=t, scout_sysid=sc + 1) for i in near]
    return dets


def _established(n: int):
    """A tracker and the naive filter bank, both holding one confirmed track per fire."""
    fires = _fires(n)
    rng = np.random.default_rng(1)
    tracker = FirespotTracker(CFG)
    bank = []
    for k in range(3):
        dets = [simulate_detection(f, (f.x_m + 3, f.y_m - 2, 60.0), rng, NOISE, t_s=float(k), scout_sysid=k + 1)
                for f in fires]
        tracker.update(float(k), dets)
        if k == 0:
            bank = [FirespotEKF.from_detection(d, CFG.spread_scale_m_s, CFG.process_noise) for d in dets]
        else:
            for f, d in zip(bank, dets):
                f.update_detection(d)
    # (a few extra tracks are expected: 0.3% of true detections fall outside the 99.7% gate)
    return fires, tracker, bank


def _naive_cycle(bank, t, dets, gate):
    for f in bank:
        f.predict_to(t)
    for d in dets:
        pose, best, best_d2 = d.scout_enu, None, gate
        for f in bank:
            H = measurement_jacobian(f.x, pose)
            S = H @ f.P @ H.T + d.noise_cov
            y = measurement_residual(d.z, measure(f.x, pose))
            d2 = float(y @ np.linalg.solve(S, y))
            if d2 < best_d2:
                best, best_d2 = f, d2
        if best is not None:
            best.update_detection(d)


def _cycle_row(n, reps):
    fires, tracker, bank = _established(n)
    rng = np.random.default_rng(2)
    cycles = [(3.0 + CYCLE_S * (k + 1), _cycle_detections(fires, 3.0 + CYCLE_S * (k + 1), rng))
              for k in range(reps)]
    ours = iter(cycles)
    ours_s = _median_s(lambda: tracker.update(*next(ours)), reps)
    naive = iter(cycles)
    n_tracks = len(tracker.tracks)
    gate = tracker._gate
    naive_reps = max(3, reps // 4) if n >= 500 else reps
    naive_s = _median_s(lambda: _naive_cycle(bank, *next(naive), gate), naive_reps)
    n_dets = statistics.median(len(c[1]) for c in cycles)
    assert len(tracker.tracks) >= n, (len(tracker.tracks), n)  # the cycles lost no fire
    return n_tracks, n_dets, ours_s, naive_s


def _update_rows(reps):
    """Per-track EKF update cost: our batched update over 100 pairs / 100 vs one filterpy update."""
    fires, tracker, bank = _established(100)
    rng = np.random.default_rng(3)
    dets = [simulate_detection(f, (f.x_m, f.y_m, 60.0), rng, NOISE, t_s=3.0) for f in fires]
    Z, poses, Rm = _det_arrays(dets)
    X, P = tracker._X.copy(), tracker._P.copy()

    def ours():
        y, S, H = batch_innovation(X, P, Z, poses, Rm)
        batch_update(X, P, y, S, H, Rm)

    f0, d0 = bank[0], dets[0]

    def naive():
        f = copy.copy(f0)
        f.x, f.P = f0.x.copy(), f0.P.copy()
        f.update(d0.z, measurement_jacobian, measure, R=d0.noise_cov, args=(d0.scout_enu,),
                 hx_args=(d0.scout_enu,), residual=measurement_residual)

    return _median_s(ours, reps) / len(dets), _median_s(naive, reps * 10)


def _forecast_rows(reps):
    """The planner's calls: position_at + position_cov_at, vs copying a filterpy EKF and predicting."""
    fires, tracker, bank = _established(30)
    tracks = tracker.tracks
    taus = np.linspace(10.0, 600.0, 20)

    def ours():
        for tr in tracks:
            for tau in taus:
                tr.position_at(tau)
                tr.position_cov_at(tau)

    def naive():
        for f in bank:
            for tau in taus:
                g = FirespotEKF(f.x, f.P, f.spread_scale_m_s, f.noise, f.t_s)
                g.predict_dt(tau)

    n = len(tracks) * len(taus)
    return _median_s(ours, reps) / n, _median_s(naive, max(3, reps // 5)) / n


def run(quick: bool = False) -> str:
    reps = 5 if quick else 40
    sizes = (10, 100) if quick else (10, 100, 500)
    per_ours, per_naive = _update_rows(reps)
    f_ours, f_naive = _forecast_rows(reps)
    cycle = [_cycle_row(n, reps) for n in sizes]
    lines = [
        "## estimators",
        "",
        "`python -m benchmarks estimators` -- EKF update cost per track and a full tracker cycle (predict all",
        f"tracks, gate, GNN-associate, update, birth/merge/miss bookkeeping) with {N_SCOUTS} scouts at 60 m each",
        f"reporting every fire in its footprint (fires on a {SPACING_M:.0f} m grid), against a naive baseline in the",
        "same run: one filterpy EKF per track in a Python loop, every detection gated against every filter (no",
        "miss bookkeeping). CPU share = cycle time x 10 Hz.",
        "",
        "| what | ours (median) | naive filterpy loop (median) | speed-up |",
        "|---|---|---|---|",
        f"| EKF update, per track | {per_ours * 1e6:.1f} us | {per_naive * 1e6:.1f} us | {per_naive / per_ours:.1f}x |",
        f"| forecast position + cov, per call | {f_ours * 1e6:.1f} us | {f_naive * 1e6:.1f} us | "
        f"{f_naive / f_ours:.1f}x |",
    ]
    for n, m, ours, naive in cycle:
        lines.append(f"| tracker cycle, {n} tracks, {m:.0f} detections | {ours * 1e3:.2f} ms ({ours * 10:.1%} of a "
                     f"core at 10 Hz) | {naive * 1e3:.2f} ms ({naive * 10:.0%}) | {naive / ours:.1f}x |")
    lines += ["", "Goal: a 500-track cycle at 10 Hz under 10% of one core."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run(quick=True))
