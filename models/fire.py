"""FARSITE-style firespot dynamics (paper Sec. II-A, Eq. 1-2), as pure functions.

Every package that needs the fire's motion model imports it from here, so the world model,
the EKF's process model and the planner's bounds can never disagree.

Conventions: x = east, y = north (ENU), angles in radians, theta is the wind azimuth measured
from north towards east, so the unit spread direction is ``D(theta) = [sin theta, cos theta]``.
The paper's spread rate ``C(R, U)`` is dimensionless-by-convention; a scenario's
``spread_scale_m_s`` turns it into metres per second: ``qdot = spread_scale * C(R, U) * D(theta)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "U_FLOOR",
    "lb",
    "lb_prime",
    "gb",
    "spread_rate",
    "spread_rate_grad",
    "spread_velocity",
    "spread_velocity_jacobian",
    "fireline_intensity_kw_m",
]

#: LB(0) = 1 makes GB(0) = 0 and sqrt(GB) non-differentiable at U = 0: clamp the wind speed.
U_FLOOR = 1e-3


def lb(u):
    """Length-to-breadth ratio ``LB(U) = 0.936 e^{0.256 U} + 0.461 e^{-0.154 U} - 0.397``."""
    u = np.maximum(u, U_FLOOR)
    return 0.936 * np.exp(0.256 * u) + 0.461 * np.exp(-0.154 * u) - 0.397


def lb_prime(u):
    """``dLB/dU``; zero below the floor, where LB is held constant."""
    uc = np.maximum(u, U_FLOOR)
    d = 0.936 * 0.256 * np.exp(0.256 * uc) - 0.461 * 0.154 * np.exp(-0.154 * uc)
    return np.where(np.asarray(u) >= U_FLOOR, d, 0.0)


def gb(u):
    """``GB(U) = LB(U)^2 - 1`` (non-negative for U >= 0)."""
    return np.maximum(lb(u) ** 2 - 1.0, 0.0)


def spread_rate(r, u):
    """``C(R, U) = R (1 - LB / (LB + sqrt(GB)))``."""
    l = lb(u)
    return r * (1.0 - l / (l + np.sqrt(gb(u))))


def spread_rate_grad(r, u):
    """Exact ``(dC/dR, dC/dU)`` (PAPER_NOTES: the paper's Eq. 33 is not the exact derivative).

    ``dC/dU = R LB'(U) / (sqrt(GB) (LB + sqrt(GB))^2)``.
    """
    l = lb(u)
    s = np.sqrt(gb(u))
    dc_dr = 1.0 - l / (l + s)
    dc_du = r * lb_prime(u) / (s * (l + s) ** 2)
    return dc_dr, dc_du


def spread_velocity(r, u, theta, spread_scale_m_s=1.0):
    """Spread velocity ``qdot`` in m/s as an array ``[..., 2]`` (east, north)."""
    c = spread_scale_m_s * spread_rate(r, u)
    return np.stack([c * np.sin(theta), c * np.cos(theta)], axis=-1)


def spread_velocity_jacobian(r, u, theta, spread_scale_m_s=1.0):
    """``d qdot / d(R, U, theta)`` as a 2x3 matrix (scalar inputs)."""
    c = spread_scale_m_s * float(spread_rate(r, u))
    dc_dr, dc_du = spread_rate_grad(r, u)
    dc_dr = spread_scale_m_s * float(dc_dr)
    dc_du = spread_scale_m_s * float(dc_du)
    st, ct = np.sin(theta), np.cos(theta)
    return np.array(
        [
            [dc_dr * st, dc_du * st, c * ct],
            [dc_dr * ct, dc_du * ct, -c * st],
        ]
    )


def fireline_intensity_kw_m(flame_height_m, tilt_deg=0.0):
    """Byram-style intensity ``I = 259.833 (h / cos(alpha))^2.174`` in kW/m."""
    return 259.833 * (np.asarray(flame_height_m) / np.cos(np.radians(tilt_deg))) ** 2.174
