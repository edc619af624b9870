"""Monte Carlo harness: scouts observing fires of the world model, many seeded runs at once.

Each run is one (terrain, spot) of the paper scenario's world, its own noise stream and its own
scout path. The filters of all runs advance together as one stacked batch through the same
vectorised predict/update the tracker uses (held equal to filterpy's EKF in test_est_reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contracts.scenario import load_scenario
from estimators.process import ProcessNoise, batch_predict
from estimators.tracker import _det_arrays, batch_innovation, batch_update
from models.camera import MeasurementNoise, initial_state_from_detection, simulate_detection, wrap_angle
from models.world import FireWorld

SCENARIO = load_scenario("paper")
K = SCENARIO.fire.spread_scale_m_s
NOISE = MeasurementNoise.from_scenario(SCENARIO)
ZERO_Q = ProcessNoise(0.0, 0.0, 0.0, 0.0)


@dataclass
class Fires:
    """Truth source: world-model spots that stay alive and moving until ``horizon_s``."""

    worlds: list
    picks: list  # (world index, spot id) per run

    def truth(self, t_s: float) -> np.ndarray:
        """True states ``(runs, 5)`` at ``t_s`` (worlds only move forwards: call with rising t)."""
        for w in self.worlds:
            w.advance_to(t_s)
        out = np.empty((len(self.picks), 5))
        for i, (wi, sid) in enumerate(self.picks):
            s = self.worlds[wi].spot(sid)
            out[i] = (s.x_m, s.y_m, s.r, s.u, s.theta_rad)
        return out

    def spots(self, t_s: float):
        for w in self.worlds:
            w.advance_to(t_s)
        return [self.worlds[wi].spot(sid) for wi, sid in self.picks]


def world_fires(n_runs: int, horizon_s: float, scenario=SCENARIO, stop_after_s: float | None = None) -> Fires:
    """Spots alive at ``horizon_s`` and still moving then; or, with ``stop_after_s``, spots that
    reach the map edge (the world's fire break) between ``stop_after_s`` and ``horizon_s``."""
    n_terr = scenario.map.n_terrains
    valid = []
    for terr in range(n_terr):
        probe = FireWorld(scenario, seed=terr)
        v0 = {sid: probe.spot(sid) for sid in probe.alive_ids()}
        moving0 = set(v0)
        if stop_after_s is not None:
            probe.advance_to(stop_after_s)
            moving0 = {sid for sid in probe.alive_ids() if probe.spot(sid).vx_m_s == v0[sid].vx_m_s}
        probe.advance_to(horizon_s)
        alive = set(probe.alive_ids())
        moving = {sid for sid in alive & set(v0) if probe.spot(sid).vx_m_s == v0[sid].vx_m_s}
        if stop_after_s is None:
            valid.append(sorted(moving))
        else:
            valid.append(sorted((moving0 & alive) - moving))
    worlds = [FireWorld(scenario, seed=terr) for terr in range(n_terr)]
    if stop_after_s is None:
        picks = [(r % n_terr, valid[r % n_terr][(r // n_terr) % len(valid[r % n_terr])]) for r in range(n_runs)]
    else:  # few spots qualify: cycle through all of them
        pool = [(terr, sid) for terr in range(n_terr) for sid in valid[terr]]
        picks = [pool[r % len(pool)] for r in range(n_runs)]
    return Fires(worlds, picks)


@dataclass
class MCResult:
    t_s: np.ndarray  # (steps,)
    nees: np.ndarray  # (steps, runs) after each update
    nis: np.ndarray  # (steps-1, runs), updates only
    err: np.ndarray  # (steps, runs, 5) estimate - truth
    X: np.ndarray  # final means
    P: np.ndarray  # final covariances
    fires: Fires | NoisyFires


def nees_of(X, P, truth):
    e = X - truth
    e[:, 4] = wrap_angle(e[:, 4])
    return e, np.einsum("ri,ri->r", e, np.linalg.solve(P, e[:, :, None])[:, :, 0])


class NoisyFires:
    """Truth that follows the filter's own stochastic model: Eq. 1-2 plus the random walks of
    ``qn`` (position and R, U, theta), integrated in small Euler-Maruyama steps."""

    def __init__(self, start: np.ndarray, qn: ProcessNoise, seed: int, step_s: float = 0.25):
        self.S = start.copy()
        self.qn, self.h, self.t = qn, step_s, 0.0
        self.rng = np.random.default_rng([seed, 99])
        self.sd = np.sqrt(np.array([qn.q_pos_m2_s, qn.q_pos_m2_s, *qn.qp]) * step_s)

    def truth(self, t_s: float) -> np.ndarray:
        from estimators.process import batch_velocity_and_jacobian
        while self.t < t_s - 1e-9:
            h = min(self.h, t_s - self.t)
            V, _ = batch_velocity_and_jacobian(self.S, K)
            self.S[:, :2] += V * h
            self.S += self.rng.normal(size=self.S.shape) * self.sd * math.sqrt(h / self.h)
            self.t += h
        return self.S.copy()

    def spots(self, t_s: float):
        from types import SimpleNamespace
        return [SimpleNamespace(x_m=s[0], y_m=s[1], r=s[2], u=s[3], theta_rad=s[4], intensity_kw_m=500.0)
                for s in self.truth(t_s)]


def run_mc(n_runs: int, n_obs: int, dt_s: float, qn: ProcessNoise, seed: int = 0, hover: bool = False,
           horizon_s: float | None = None, altitude_m=(40.0, 80.0), truth_noise: ProcessNoise | None = None,
           scenario=SCENARIO, stop_after_s: float | None = None) -> MCResult:
    """``n_obs`` detections per run, ``dt_s`` apart; the scout circles near the fire (or hovers).

    Truth: world-model fires, or with ``truth_noise`` fires that start as world-model fires and
    then follow the stochastic model with those intensities.
    """
    fires = world_fires(n_runs, horizon_s if horizon_s is not None else n_obs * dt_s, scenario, stop_after_s)
    k_scale = scenario.fire.spread_scale_m_s
    if truth_noise is not None:
        fires = NoisyFires(fires.truth(0.0), truth_noise, seed)
    rngs = [np.random.default_rng([seed, r]) for r in range(n_runs)]
    alt = np.array([g.uniform(*altitude_m) for g in rngs])
    rho = np.array([0.0 if hover else g.uniform(0.0, 20.0) for g in rngs])
    ph0 = np.array([g.uniform(0, 2 * math.pi) for g in rngs])
    anchor = None
    X = P = None
    ts, nees, nis, errs = [], [], [], []
    for k in range(n_obs):
        t = k * dt_s
        spots = fires.spots(t)
        if anchor is None:
            anchor = np.array([[s.x_m, s.y_m] for s in spots])
        centre = anchor if hover else np.array([[s.x_m, s.y_m] for s in spots])
        ang = ph0 + 0.05 * t
        poses = np.column_stack([centre[:, 0] + rho * np.cos(ang), centre[:, 1] + rho * np.sin(ang), alt])
        dets = [simulate_detection(s, p, g, NOISE, t_s=t) for s, p, g in zip(spots, poses, rngs)]
        if k == 0:
            init = [initial_state_from_detection(d) for d in dets]
            X = np.array([a for a, _ in init])
            P = np.array([b for _, b in init])
        else:
            X, P = batch_predict(X, P, dt_s, k_scale, qn)
            Z, pz, Rm = _det_arrays(dets)
            y, S, H = batch_innovation(X, P, Z, pz, Rm)
            nis.append(np.einsum("ri,ri->r", y, np.linalg.solve(S, y[:, :, None])[:, :, 0]))
            X, P = batch_update(X, P, y, S, H, Rm)
        truth = np.array([[s.x_m, s.y_m, s.r, s.u, s.theta_rad] for s in spots])
        e, ne = nees_of(X, P, truth)
        ts.append(t)
        nees.append(ne)
        errs.append(e)
    return MCResult(np.array(ts), np.array(nees), np.array(nis), np.array(errs), X, P, fires)
