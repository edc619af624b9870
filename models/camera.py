"""The camera measurement contract and its model (paper Sec. V-A, Eq. 10, 34-40 as corrected).

A scout's camera reports, for one firespot, its per-axis looking angles and noisy direct
readings of the fire parameters R, U, theta plus the fireline intensity. The SITL camera, the
policy environment and the ground station all use this module, so the measurement model is
written once.

Measurement ``z = [phi_x, phi_y, R, U, theta]`` with
``phi_x = atan2(qx - px, pz)``, ``phi_y = atan2(qy - py, pz)`` (ENU; ``pz`` = the scout's height
above the ground, flat terrain).

Deviation from the paper: Eq. 10 and the text under Eq. 34 literally read
``phi_x = atan(pz / d)``, ``phi_y = atan(d / pz)`` with ``d = |q - p|``. Those two angles sum to
pi/2 and only carry the range d, so the fire is unobservable along a circle around the scout and
the derivatives blow up overhead (d = 0). We use the per-axis looking angles of Fig. 4's intent;
:func:`literal_angles` keeps the literal model for the test that shows its unobservability.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from contracts.scenario import ScoutConfig

__all__ = [
    "DIM_Z",
    "Detection",
    "MeasurementNoise",
    "wrap_angle",
    "measure",
    "measurement_jacobian",
    "measurement_residual",
    "initial_state_from_detection",
    "simulate_detection",
    "simulate_clutter",
    "simulate_scan",
    "literal_angles",
    "footprint_radius_m",
]

DIM_Z = 5
#: indices of the measurement components that are angles (wrapped in residuals)
_ANGLE_Z = (0, 1, 4)


def wrap_angle(a):
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


#: The scenario schema holds the noise defaults once.
_SCOUT = ScoutConfig()


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of one detection's measured components."""

    angle_std_rad: float = _SCOUT.angle_noise_rad
    r_std: float = _SCOUT.r_noise
    u_std: float = _SCOUT.u_noise
    theta_std_rad: float = _SCOUT.theta_noise_rad
    intensity_rel_std: float = 0.1  # multiplicative (log-normal) noise of the intensity reading

    @classmethod
    def from_scenario(cls, scenario) -> MeasurementNoise:
        s = scenario.scouts
        return cls(s.angle_noise_rad, s.r_noise, s.u_noise, s.theta_noise_rad)

    def covariance(self) -> np.ndarray:
        """The 5x5 measurement noise covariance Gamma."""
        return np.diag([self.angle_std_rad, self.angle_std_rad, self.r_std, self.u_std, self.theta_std_rad]) ** 2


@dataclass(frozen=True)
class Detection:
    """One camera detection of one firespot (also the payload of the custom MAVLink message).

    Scout pose is ENU metres from the scenario home; ``scout_u_m`` is the height above the
    (flat) ground. ``phi_x_rad = atan2(qx - px, pz)``, ``phi_y_rad = atan2(qy - py, pz)``.
    """

    t_s: float
    scout_sysid: int
    scout_e_m: float
    scout_n_m: float
    scout_u_m: float
    phi_x_rad: float
    phi_y_rad: float
    r_meas: float
    u_meas: float
    theta_meas_rad: float
    intensity_kw_m: float
    angle_std_rad: float
    r_std: float
    u_std: float
    theta_std_rad: float

    @property
    def z(self) -> np.ndarray:
        return np.array([self.phi_x_rad, self.phi_y_rad, self.r_meas, self.u_meas, self.theta_meas_rad])

    @property
    def scout_enu(self) -> np.ndarray:
        return np.array([self.scout_e_m, self.scout_n_m, self.scout_u_m])

    @property
    def noise_cov(self) -> np.ndarray:
        return np.diag([self.angle_std_rad, self.angle_std_rad, self.r_std, self.u_std, self.theta_std_rad]) ** 2

    @property
    def ground_enu(self) -> np.ndarray:
        """Where the looking angles hit the ground (the inverse model's position)."""
        pz = self.scout_u_m
        return np.array([self.scout_e_m + pz * math.tan(self.phi_x_rad),
                         self.scout_n_m + pz * math.tan(self.phi_y_rad)])

    def problem(self) -> str | None:
        """Why this detection cannot be used (None if it can): for dropping malformed input."""
        vals = (self.t_s, self.scout_e_m, self.scout_n_m, self.scout_u_m, self.phi_x_rad, self.phi_y_rad,
                self.r_meas, self.u_meas, self.theta_meas_rad, self.intensity_kw_m,
                self.angle_std_rad, self.r_std, self.u_std, self.theta_std_rad)
        try:
            if not all(math.isfinite(float(v)) for v in vals):
                return "non-finite field"
        except (TypeError, ValueError):
            return "non-numeric field"
        if self.scout_u_m <= 0.0:
            return f"scout_u_m = {self.scout_u_m} must be > 0 (height above ground)"
        if abs(self.phi_x_rad) >= math.pi / 2 - 1e-3 or abs(self.phi_y_rad) >= math.pi / 2 - 1e-3:
            return "looking angle at or beyond the horizon"
        if min(self.angle_std_rad, self.r_std, self.u_std, self.theta_std_rad) <= 0.0:
            return "noise standard deviations must be > 0"
        return None

    def to_dict(self) -> dict:
        """Plain dict of the fields (e.g. for the MAVLink message or JSON)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        """Inverse of :meth:`to_dict`; ValueError naming missing or unknown keys."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in d]
        extra = [k for k in d if k not in names]
        if missing or extra:
            raise ValueError(f"Detection fields: missing {missing}, unknown {extra}")
        return cls(**{n: (int(d[n]) if n == "scout_sysid" else float(d[n])) for n in names})

    @classmethod
    def from_truth(cls, spot, scout_enu, rng: np.random.Generator, noise: MeasurementNoise, t_s: float | None = None,
                   scout_sysid: int = 0) -> Detection:
        """Alias of :func:`simulate_detection`."""
        return simulate_detection(spot, scout_enu, rng, noise, t_s=t_s, scout_sysid=scout_sysid)


def measure(x, scout_enu) -> np.ndarray:
    """Noise-free measurement ``h(x)`` of state ``x = [qx, qy, R, U, theta]`` from ``scout_enu``."""
    pz = scout_enu[2]
    return np.array([math.atan2(x[0] - scout_enu[0], pz), math.atan2(x[1] - scout_enu[1], pz), x[2], x[3], x[4]])


def measurement_jacobian(x, scout_enu) -> np.ndarray:
    """Exact ``H = dh/dx`` (5x5). Only the displacement to the scout and its height enter."""
    pz = scout_enu[2]
    dx, dy = x[0] - scout_enu[0], x[1] - scout_enu[1]
    H = np.eye(DIM_Z)
    H[0, 0] = pz / (pz * pz + dx * dx)
    H[1, 1] = pz / (pz * pz + dy * dy)
    return H


def measurement_residual(z, hx) -> np.ndarray:
    """``z - h(x)`` with the angle components wrapped (filterpy's ``residual`` hook)."""
    y = np.asarray(z, dtype=float) - np.asarray(hx, dtype=float)
    y[..., _ANGLE_Z] = wrap_angle(y[..., _ANGLE_Z])
    return y


def initial_state_from_detection(det: Detection) -> tuple[np.ndarray, np.ndarray]:
    """Inverse model: state mean and covariance of a new track from one detection.

    Position ``q = p + pz tan(phi)`` with its linearised covariance (``dq/dphi = pz sec^2 phi``);
    R, U, theta are taken as measured with their measurement variances (a flat prior).
    """
    x = np.array([*det.ground_enu, det.r_meas, det.u_meas, float(wrap_angle(det.theta_meas_rad))])
    pz = det.scout_u_m
    gx = pz / math.cos(det.phi_x_rad) ** 2
    gy = pz / math.cos(det.phi_y_rad) ** 2
    P = np.diag([(gx * det.angle_std_rad) ** 2, (gy * det.angle_std_rad) ** 2,
                 det.r_std**2, det.u_std**2, det.theta_std_rad**2])
    return x, P


def _noisy_reading(spot, scout_enu, rng, noise):
    p = np.asarray(scout_enu, dtype=float)
    phi_x = math.atan2(spot.x_m - p[0], p[2]) + rng.normal(0.0, noise.angle_std_rad)
    phi_y = math.atan2(spot.y_m - p[1], p[2]) + rng.normal(0.0, noise.angle_std_rad)
    r = spot.r + rng.normal(0.0, noise.r_std)
    u = spot.u + rng.normal(0.0, noise.u_std)
    th = float(wrap_angle(spot.theta_rad + rng.normal(0.0, noise.theta_std_rad)))
    inten = spot.intensity_kw_m * math.exp(rng.normal(0.0, noise.intensity_rel_std))
    return phi_x, phi_y, r, u, th, inten


def simulate_detection(spot, scout_enu, rng: np.random.Generator, noise: MeasurementNoise, t_s: float | None = None,
                       scout_sysid: int = 0) -> Detection:
    """A realistic detection of ``spot`` (a :class:`models.world.SpotTruth` or anything with ``x_m, y_m,
    r, u, theta_rad, intensity_kw_m``) seen from ``scout_enu = (e, n, height)``.

    Gaussian noise on each looking angle and on R, U, theta (as the filter assumes); log-normal
    noise on the intensity. Deciding *whether* the camera sees the spot (footprint, detection
    probability) is the caller's business.
    """
    p = np.asarray(scout_enu, dtype=float)
    phi_x, phi_y, r, u, th, inten = _noisy_reading(spot, p, rng, noise)
    return Detection(
        t_s=float(t_s if t_s is not None else 0.0), scout_sysid=int(scout_sysid),
        scout_e_m=float(p[0]), scout_n_m=float(p[1]), scout_u_m=float(p[2]),
        phi_x_rad=phi_x, phi_y_rad=phi_y, r_meas=r, u_meas=u, theta_meas_rad=th, intensity_kw_m=inten,
        angle_std_rad=noise.angle_std_rad, r_std=noise.r_std, u_std=noise.u_std, theta_std_rad=noise.theta_std_rad,
    )


def simulate_clutter(scout_enu, footprint_radius_m: float, rng: np.random.Generator, noise: MeasurementNoise,
                     t_s: float = 0.0, scout_sysid: int = 0, r_range=(0.1, 12.0), u_range=(0.1, 10.0),
                     intensity_range_kw_m=(60.0, 1500.0)) -> Detection:
    """A false detection: uniform over the camera footprint disc, random plausible R, U, theta."""
    p = np.asarray(scout_enu, dtype=float)
    rad = footprint_radius_m * math.sqrt(rng.uniform())
    ang = rng.uniform(0.0, 2 * math.pi)
    e, n = p[0] + rad * math.cos(ang), p[1] + rad * math.sin(ang)
    return Detection(
        t_s=float(t_s), scout_sysid=int(scout_sysid), scout_e_m=float(p[0]), scout_n_m=float(p[1]),
        scout_u_m=float(p[2]), phi_x_rad=math.atan2(e - p[0], p[2]), phi_y_rad=math.atan2(n - p[1], p[2]),
        r_meas=float(rng.uniform(*r_range)), u_meas=float(rng.uniform(*u_range)),
        theta_meas_rad=float(rng.uniform(-math.pi, math.pi)), intensity_kw_m=float(rng.uniform(*intensity_range_kw_m)),
        angle_std_rad=noise.angle_std_rad, r_std=noise.r_std, u_std=noise.u_std, theta_std_rad=noise.theta_std_rad,
    )


def simulate_scan(spots, scout_enu, rng: np.random.Generator, noise: MeasurementNoise, footprint_radius_m: float,
                  t_s: float, scout_sysid: int = 0, detection_probability: float = 1.0, clutter_rate_per_s: float = 0.0,
                  dt_s: float = 0.0) -> list[Detection]:
    """One camera frame: every spot whose ground distance to the scout is within the footprint is
    detected with ``detection_probability``; plus Poisson(``clutter_rate_per_s * dt_s``) false
    detections. One shared model for the SITL camera and the policy environment."""
    p = np.asarray(scout_enu, dtype=float)
    out = []
    for s in spots:
        if math.hypot(s.x_m - p[0], s.y_m - p[1]) <= footprint_radius_m and rng.uniform() < detection_probability:
            out.append(simulate_detection(s, p, rng, noise, t_s=t_s, scout_sysid=scout_sysid))
    for _ in range(rng.poisson(clutter_rate_per_s * dt_s) if clutter_rate_per_s > 0 else 0):
        out.append(simulate_clutter(p, footprint_radius_m, rng, noise, t_s=t_s, scout_sysid=scout_sysid))
    return out


def literal_angles(q, scout_enu) -> np.ndarray:
    """The paper's literal Eq. 10 / Sec. A angles ``[atan(pz/d), atan(d/pz)]`` (unobservable; tests only)."""
    d = math.hypot(q[0] - scout_enu[0], q[1] - scout_enu[1])
    pz = scout_enu[2]
    return np.array([math.atan2(pz, d), math.atan2(d, pz)])


def footprint_radius_m(height_m: float, half_angle_deg: float) -> float:
    """Radius of the ground disc a nadir camera sees from ``height_m``."""
    return max(height_m, 0.0) * math.tan(math.radians(half_angle_deg))
