"""Firespot process model (paper Eq. 1-2, Eq. 30-33 corrected) and its exact covariance forecast.

State ``x = [qx, qy, R, U, theta]`` (ENU metres, fire parameters). The scout pose is a known
input from GPS, which is what the paper's 8-state form (Eq. 30, zero dynamics rows for the UAV
position) amounts to; the 5-state form drops the three dead rows.

Mean: ``q <- q + dt * k C(R, U) D(theta)`` (``k`` = the scenario's ``spread_scale_m_s``), R, U,
theta constant. Noise: continuous white noise of intensities ``Qc = diag(q_pos, q_pos, q_R,
q_U, q_theta)`` (random walks). The world's fires (:mod:`models.world`) follow the mean law
exactly, with no diffusion, so the shipped intensities are all 0 (docs/ESTIMATORS.md, "Process
noise"); the random walks are kept for worlds that drift. They are discretised exactly for the
linearised model ``A = [[0, J], [0, 0]]`` (``J = d qdot / d(R, U, theta)`` from
:mod:`models.fire`, exact derivatives, not the paper's Eq. 33):

    F(dt) = [[I, dt J], [0, I]]
    Q(dt) = [[q_pos dt I + dt^3/3 J Qp J^T, dt^2/2 J Qp], [dt^2/2 Qp J^T, Qp dt]]

Because a prediction step leaves the mean of R, U, theta unchanged, J is constant along a
prediction and ``F(a + b) = F(a) F(b)``, ``Q(a + b) = F(b) Q(a) F(b)^T + Q(b)``: predicting over
tau in one step or in many gives the same mean and covariance (checked in tests). That is what
makes :func:`forecast` closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.scenario import EstimatorConfig
from models.fire import spread_rate, spread_rate_grad, spread_velocity, spread_velocity_jacobian

__all__ = [
    "DIM_X",
    "ProcessNoise",
    "velocity",
    "fx",
    "process_jacobian",
    "process_noise",
    "batch_velocity_and_jacobian",
    "edge_time",
    "batch_predict",
    "forecast",
]

DIM_X = 5

#: The scenario schema holds every default once; the estimator's own defaults are read from it.
_DEFAULTS = EstimatorConfig()


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous random-walk intensities (variance per second); 0 = the world model's fires (no drift)."""

    q_pos_m2_s: float = _DEFAULTS.q_pos_m2_s
    q_r_per_s: float = _DEFAULTS.q_r_per_s
    q_u_per_s: float = _DEFAULTS.q_u_per_s
    q_theta_rad2_s: float = _DEFAULTS.q_theta_rad2_s

    @classmethod
    def from_scenario(cls, scenario) -> ProcessNoise:
        e = scenario.estimator
        return cls(e.q_pos_m2_s, e.q_r_per_s, e.q_u_per_s, e.q_theta_rad2_s)

    @property
    def qp(self) -> np.ndarray:
        """Diagonal of the parameter block ``Qp``."""
        return np.array([self.q_r_per_s, self.q_u_per_s, self.q_theta_rad2_s])


def velocity(x, spread_scale_m_s: float) -> np.ndarray:
    """Mean spread velocity (east, north) in m/s of state ``x``."""
    return spread_velocity(x[2], x[3], x[4], spread_scale_m_s)


def fx(x, dt: float, spread_scale_m_s: float) -> np.ndarray:
    """Process model mean: one step of Eq. 1-2."""
    out = np.array(x, dtype=float)
    out[:2] += dt * velocity(x, spread_scale_m_s)
    return out


def process_jacobian(x, dt: float, spread_scale_m_s: float) -> np.ndarray:
    """``F = d fx / dx`` (5x5), exact."""
    F = np.eye(DIM_X)
    F[:2, 2:] = dt * spread_velocity_jacobian(x[2], x[3], x[4], spread_scale_m_s)
    return F


def process_noise(x, dt: float, spread_scale_m_s: float, noise: ProcessNoise) -> np.ndarray:
    """Exactly discretised process noise ``Q(dt)`` (5x5) of the model linearised at ``x``."""
    J = spread_velocity_jacobian(x[2], x[3], x[4], spread_scale_m_s)
    qp = noise.qp
    JQ = J * qp  # J @ diag(qp)
    Q = np.zeros((DIM_X, DIM_X))
    Q[:2, :2] = noise.q_pos_m2_s * dt * np.eye(2) + dt**3 / 3.0 * JQ @ J.T
    Q[:2, 2:] = dt**2 / 2.0 * JQ
    Q[2:, :2] = Q[:2, 2:].T
    Q[2:, 2:] = np.diag(qp * dt)
    return Q


def batch_velocity_and_jacobian(X: np.ndarray, spread_scale_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocities ``(N, 2)`` and Jacobians ``J (N, 2, 3)`` of many states at once."""
    r, u, th = X[:, 2], X[:, 3], X[:, 4]
    c = spread_scale_m_s * spread_rate(r, u)
    dc_dr, dc_du = spread_rate_grad(r, u)
    dc_dr = spread_scale_m_s * dc_dr
    dc_du = spread_scale_m_s * dc_du
    st, ct = np.sin(th), np.cos(th)
    V = np.stack([c * st, c * ct], axis=-1)
    J = np.empty((len(X), 2, 3))
    J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = dc_dr * st, dc_du * st, c * ct
    J[:, 1, 0], J[:, 1, 1], J[:, 1, 2] = dc_dr * ct, dc_du * ct, -c * st
    return V, J


def _propagate_blocks(P: np.ndarray, J: np.ndarray, tau, noise: ProcessNoise) -> np.ndarray:
    """``F(tau) P F(tau)^T + Q(tau)`` for stacked ``P (N,5,5)``, ``J (N,2,3)``, ``tau`` scalar or (N,)."""
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (len(P),))[:, None, None]
    A, B, C = P[:, :2, :2], P[:, :2, 2:], P[:, 2:, 2:]
    JC = J @ C
    JBt = J @ B.transpose(0, 2, 1)
    JQ = J * noise.qp
    out = np.empty_like(P)
    out[:, :2, :2] = (A + tau * (JBt + JBt.transpose(0, 2, 1)) + tau**2 * (JC @ J.transpose(0, 2, 1))
                      + tau * noise.q_pos_m2_s * np.eye(2) + tau**3 / 3.0 * (JQ @ J.transpose(0, 2, 1)))
    out[:, :2, 2:] = B + tau * JC + tau**2 / 2.0 * JQ
    out[:, 2:, :2] = out[:, :2, 2:].transpose(0, 2, 1)
    out[:, 2:, 2:] = C + tau * (np.eye(3) * noise.qp)
    return out


def edge_time(Q: np.ndarray, V: np.ndarray, bounds_m) -> np.ndarray:
    """Time ``(N,)`` for mean positions ``Q`` moving at ``V`` to reach the map edge ``[0, w] x [0, h]``:
    0 if already at/beyond it and moving outwards, inf if never (or ``bounds_m`` is None)."""
    t = np.full(len(Q), np.inf)
    if bounds_m is None:
        return t
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, hi in enumerate(bounds_m):
            v, q = V[:, k], Q[:, k]
            tk = np.where(v > 0, (hi - q) / v, np.where(v < 0, -q / v, np.inf))
            t = np.minimum(t, tk)
    return np.maximum(t, 0.0)


def _add_stopped_noise(P: np.ndarray, tau, noise: ProcessNoise) -> None:
    """In place: the random walks of a stopped fire (F = I) over ``tau (N,)``."""
    for i, q in enumerate((noise.q_pos_m2_s, noise.q_pos_m2_s, *noise.qp)):
        P[:, i, i] += q * tau


def batch_predict(X: np.ndarray, P: np.ndarray, dt, spread_scale_m_s: float, noise: ProcessNoise,
                  bounds_m=None) -> tuple[np.ndarray, np.ndarray]:
    """EKF prediction of many tracks at once (new arrays): the same as ``F P F^T + Q`` per track.

    With ``bounds_m = (width, height)`` the map edge is a fire break, as in the world model: a mean
    that reaches it stops there (the step is split at that time; afterwards F = I and only the
    random walks act). Splitting keeps one step over tau equal to many smaller ones.
    """
    V, J = batch_velocity_and_jacobian(X, spread_scale_m_s)
    dtv = np.broadcast_to(np.asarray(dt, dtype=float), (len(X),))
    t1 = np.minimum(dtv, edge_time(X[:, :2], V, bounds_m))
    Xn = X.copy()
    Xn[:, :2] += t1[:, None] * V
    Pn = _propagate_blocks(P, J, t1, noise)
    t2 = dtv - t1
    if np.any(t2 > 0.0):
        _add_stopped_noise(Pn, t2, noise)
    return Xn, Pn


def forecast(x, P, tau_s: float, spread_scale_m_s: float, noise: ProcessNoise,
             bounds_m=None) -> tuple[np.ndarray, np.ndarray]:
    """Predicted state mean and covariance ``tau_s`` ahead, prediction steps only (no measurements)."""
    Xn, Pn = batch_predict(np.asarray(x, float)[None], np.asarray(P, float)[None], tau_s, spread_scale_m_s, noise,
                           bounds_m)
    return Xn[0], Pn[0]
