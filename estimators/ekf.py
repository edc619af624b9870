"""One firespot's EKF on filterpy's ``ExtendedKalmanFilter`` (paper Sec. V-A, Appendix A).

This is the single-track reference filter. The multi-target tracker runs the same equations
vectorised over all its tracks (:mod:`estimators.tracker`); a test holds the two equal to 1e-9.

filterpy's EKF predicts the mean linearly (``x = F x``); we override ``predict_x`` with the
nonlinear Eq. 1-2 and set ``F``/``Q`` per step, and pass the wrapped-angle residual to
``update``. The covariance update is filterpy's Joseph form.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from models.camera import (
    DIM_Z,
    Detection,
    initial_state_from_detection,
    measure,
    measurement_jacobian,
    measurement_residual,
)

from .process import DIM_X, ProcessNoise, fx, process_jacobian, process_noise

__all__ = ["FirespotEKF"]


class FirespotEKF(ExtendedKalmanFilter):
    """EKF over ``x = [qx, qy, R, U, theta]``; the scout pose is a known input per update."""

    def __init__(self, x0, P0, spread_scale_m_s: float, noise: ProcessNoise, t_s: float = 0.0):
        super().__init__(dim_x=DIM_X, dim_z=DIM_Z)
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.spread_scale_m_s = float(spread_scale_m_s)
        self.noise = noise
        self.t_s = float(t_s)

    @classmethod
    def from_detection(cls, det: Detection, spread_scale_m_s: float, noise: ProcessNoise) -> FirespotEKF:
        x0, P0 = initial_state_from_detection(det)
        return cls(x0, P0, spread_scale_m_s, noise, t_s=det.t_s)

    def predict_x(self, u=0):
        self.x = fx(self.x, self._dt, self.spread_scale_m_s)

    def predict_dt(self, dt: float) -> None:
        """One prediction step of ``dt`` seconds (F and Q linearised at the prior mean)."""
        self._dt = float(dt)
        self.F = process_jacobian(self.x, dt, self.spread_scale_m_s)
        self.Q = process_noise(self.x, dt, self.spread_scale_m_s, self.noise)
        self.predict()
        self.t_s += dt

    def predict_to(self, t_s: float) -> None:
        if t_s > self.t_s:
            self.predict_dt(t_s - self.t_s)

    def update_detection(self, det: Detection) -> None:
        """Predict to the detection time, then the EKF update with its looking angles and R/U/theta."""
        self.predict_to(det.t_s)
        pose = det.scout_enu
        self.update(det.z, measurement_jacobian, measure, R=det.noise_cov, args=(pose,), hx_args=(pose,),
                    residual=measurement_residual)
