"""Monte Carlo harness: a scout circling fires of the SITL's own world, many seeded runs at once.

Each run is one initial spot of one terrain of a scenario's ``models.world.FireWorld``, its own
noise stream and its own scout circle. The filters of all runs advance together as one stacked
batch through the same vectorised predict/update the tracker uses (held equal to filterpy's EKF in
test_est_reference).

The defaults are the shipped configuration: the scenario's process noise (``[estimator]``), its
measurement noise and scout altitude (``[scouts]``), one look per world step (``sim.world_rate_hz``,
the SITL camera's frame rate) and the map edge as a fire break, as in the tracker. A test that
overrides one of them is using a test-only configuration and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contracts.scenario import load_scenario
from estimators.process import ProcessNoise, batch_predict, batch_velocity_and_jacobian
from estimators.tracker import _det_arrays, batch_innovation, batch_update
from models.camera import MeasurementNoise, initial_state_from_detection, simulate_detection, wrap_angle
from models.world import FireWorld

SHIPPED = ("demo", "paper")
SCENARIO = load_scenario("paper")
K = SCENARIO.fire.spread_scale_m_s
NOISE = MeasurementNoise.from_scenario(SCENARIO)
ZERO_Q = ProcessNoise(0.0, 0.0, 0.0, 0.0)
#: The random walks shipped before issue 13; test-only now (truth that drifts, the over-caution check).
OLD_Q = ProcessNoise(0.01, 1e-4, 1e-4, 1e-5)


@dataclass
class Fires:
    """Truth source: world-model spots, one per run."""

    worlds: list
    picks: list  # (world index, spot id) per run

    def spots(self, t_s: float):
        """``SpotTruth`` per run at ``t_s`` (worlds only move forwards: call with rising t)."""
        for w in self.worlds:
            w.advance_to(t_s)
        return [self.worlds[wi].spot(sid) for wi, sid in self.picks]

    def truth(self, t_s: float) -> np.ndarray:
        """True states ``(runs, 5)`` at ``t_s``."""
        return np.array([[s.x_m, s.y_m, s.r, s.u, s.theta_rad] for s in self.spots(t_s)])


def world_fires(n_runs: int, horizon_s: float, scenario=SCENARIO, stop_after_s: float | None = None,
                moving_only: bool = False) -> Fires:
    """Initial spots still alive at ``horizon_s`` (the tracker would have lost the others), cycled
    over the scenario's terrains; ``moving_only`` leaves out those stopped at the map edge by then.
    With ``stop_after_s``: only spots that reach the map edge between ``stop_after_s`` and ``horizon_s``."""
    pool = []
    for terr in range(scenario.map.n_terrains):
        probe = FireWorld(scenario, seed=terr)
        v0 = {sid: probe.spot(sid).vx_m_s for sid in probe.alive_ids()}
        moving0 = set(v0)
        if stop_after_s is not None:
            probe.advance_to(stop_after_s)
            moving0 = {sid for sid in probe.alive_ids() if probe.spot(sid).vx_m_s == v0[sid]}
        probe.advance_to(horizon_s)
        alive = set(probe.alive_ids()) & set(v0)
        moving = {sid for sid in alive if probe.spot(sid).vx_m_s == v0[sid]}
        keep = (moving0 & alive) - moving if stop_after_s is not None else moving if moving_only else alive
        pool.append(sorted(keep))
    flat = []  # interleaved over terrains, so a small batch still sees every terrain
    for k in range(max(map(len, pool))):
        flat.extend((terr, ids[k]) for terr, ids in enumerate(pool) if k < len(ids))
    worlds = [FireWorld(scenario, seed=terr) for terr in range(scenario.map.n_terrains)]
    return Fires(worlds, [flat[r % len(flat)] for r in range(n_runs)])


@dataclass
class MCResult:
    t_s: np.ndarray  # (steps,)
    nees: np.ndarray  # (steps, runs) after each update
    nis: np.ndarray  # (steps-1, runs), updates only
    err: np.ndarray  # (steps, runs, 5) estimate - truth
    ratio: np.ndarray  # (steps, runs, 5) err^2 / diag(P): each state's own normalised error
    X: np.ndarray  # final means
    P: np.ndarray  # final covariances
    fires: Fires | NoisyFires
    qn: ProcessNoise  # the filter's process noise
    k_scale: float
    bounds: tuple | None  # the map (a fire break) or None


def nees_of(X, P, truth):
    e = X - truth
    e[:, 4] = wrap_angle(e[:, 4])
    return e, np.einsum("ri,ri->r", e, np.linalg.solve(P, e[:, :, None])[:, :, 0])


class NoisyFires:
    """Truth that follows the filter's own stochastic model: Eq. 1-2 plus the random walks of
    ``qn`` (position and R, U, theta), integrated in small Euler-Maruyama steps."""

    def __init__(self, start: np.ndarray, qn: ProcessNoise, seed: int, k_scale: float, step_s: float = 0.25):
        self.S = start.copy()
        self.qn, self.k, self.h, self.t = qn, k_scale, step_s, 0.0
        self.rng = np.random.default_rng([seed, 99])
        self.sd = np.sqrt(np.array([qn.q_pos_m2_s, qn.q_pos_m2_s, *qn.qp]) * step_s)

    def truth(self, t_s: float) -> np.ndarray:
        while self.t < t_s - 1e-9:
            h = min(self.h, t_s - self.t)
            V, _ = batch_velocity_and_jacobian(self.S, self.k)
            self.S[:, :2] += V * h
            self.S += self.rng.normal(size=self.S.shape) * self.sd * math.sqrt(h / self.h)
            self.t += h
        return self.S.copy()

    def spots(self, t_s: float):
        from types import SimpleNamespace
        return [SimpleNamespace(x_m=s[0], y_m=s[1], r=s[2], u=s[3], theta_rad=s[4], intensity_kw_m=500.0)
                for s in self.truth(t_s)]


def run_mc(n_runs: int, n_obs: int, scenario=SCENARIO, *, dt_s: float | None = None, qn: ProcessNoise | None = None,
           seed: int = 0, hover: bool = False, horizon_s: float | None = None, altitude_m=None,
           truth_noise: ProcessNoise | None = None, stop_after_s: float | None = None, bounded: bool = True,
           moving_only: bool = False) -> MCResult:
    """``n_obs`` detections per run, ``dt_s`` apart; the scout circles the fire (radius U(0, 20) m) or
    hovers where it first saw it. ``None`` means the scenario's value (see the module docstring);
    ``altitude_m`` may be a ``(lo, hi)`` range drawn per run (test-only).

    Truth: world-model fires, or with ``truth_noise`` fires that start as world-model fires and
    then follow the stochastic model with those intensities (test-only).
    """
    dt_s = 1.0 / scenario.sim.world_rate_hz if dt_s is None else dt_s
    qn = ProcessNoise.from_scenario(scenario) if qn is None else qn
    altitude_m = (scenario.scouts.altitude_m,) * 2 if altitude_m is None else altitude_m
    noise = MeasurementNoise.from_scenario(scenario)
    k_scale = scenario.fire.spread_scale_m_s
    bounds = (scenario.map.width_m, scenario.map.height_m) if bounded else None
    horizon = horizon_s if horizon_s is not None else (n_obs - 1) * dt_s
    fires = world_fires(n_runs, horizon, scenario, stop_after_s, moving_only)
    if truth_noise is not None:
        fires = NoisyFires(fires.truth(0.0), truth_noise, seed, k_scale)
    rngs = [np.random.default_rng([seed, r]) for r in range(n_runs)]
    alt = np.array([g.uniform(*altitude_m) for g in rngs])
    rho = np.array([0.0 if hover else g.uniform(0.0, 20.0) for g in rngs])
    ph0 = np.array([g.uniform(0, 2 * math.pi) for g in rngs])
    anchor = None
    X = P = None
    ts, nees, nis, errs, ratios = [], [], [], [], []
    for k in range(n_obs):
        t = k * dt_s
        spots = fires.spots(t)
        if anchor is None:
            anchor = np.array([[s.x_m, s.y_m] for s in spots])
        centre = anchor if hover else np.array([[s.x_m, s.y_m] for s in spots])
        ang = ph0 + 0.05 * t
        poses = np.column_stack([centre[:, 0] + rho * np.cos(ang), centre[:, 1] + rho * np.sin(ang), alt])
        dets = [simulate_detection(s, p, g, noise, t_s=t) for s, p, g in zip(spots, poses, rngs)]
        if k == 0:
            init = [initial_state_from_detection(d) for d in dets]
            X = np.array([a for a, _ in init])
            P = np.array([b for _, b in init])
        else:
            X, P = batch_predict(X, P, dt_s, k_scale, qn, bounds)
            Z, pz, Rm = _det_arrays(dets)
            y, S, H = batch_innovation(X, P, Z, pz, Rm)
            nis.append(np.einsum("ri,ri->r", y, np.linalg.solve(S, y[:, :, None])[:, :, 0]))
            X, P = batch_update(X, P, y, S, H, Rm)
        truth = np.array([[s.x_m, s.y_m, s.r, s.u, s.theta_rad] for s in spots])
        e, ne = nees_of(X, P, truth)
        ts.append(t)
        nees.append(ne)
        errs.append(e)
        ratios.append(e**2 / np.diagonal(P, axis1=1, axis2=2))
    return MCResult(np.array(ts), np.array(nees), np.array(nis), np.array(errs), np.array(ratios), X, P, fires, qn,
                    k_scale, bounds)


def forecast_d2(res: MCResult, tau_s: float) -> np.ndarray:
    """Mahalanobis d^2 of the true position ``tau_s`` after the last look under the filter's own forecast
    (prediction steps only, its own process noise and map bounds); call with rising ``tau_s``."""
    Xf, Pf = batch_predict(res.X, res.P, tau_s, res.k_scale, res.qn, res.bounds)
    e = Xf[:, :2] - res.fires.truth(res.t_s[-1] + tau_s)[:, :2]
    return np.einsum("ri,ri->r", e, np.linalg.solve(Pf[:, :2, :2], e[:, :, None])[:, :, 0])
