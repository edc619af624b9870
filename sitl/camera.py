"""The scouts' downward cameras: which firespots each frame sees, and the detections it reports.

A gimbal-stabilised nadir camera with half-angle ``alpha`` (``scouts.camera_half_angle_deg``)
at height ``h`` above the flat ground sees the disc of radius ``h tan(alpha)`` under the scout.
Each frame, every live spot inside that disc is detected with ``detection_probability``; a
detection carries the measurement model of :mod:`models.camera` (written once there:
per-axis looking angles plus direct noisy R, U, theta, intensity) with the scenario's noise
(``angle_noise_rad``, ``r_noise``, ``u_noise``, ``theta_noise_rad``). False detections arrive as
a Poisson process of ``clutter_rate_per_s`` per scout, uniform over the footprint.

Frames are taken at the world rate (``sim.world_rate_hz``), when the world has just been
advanced, so truth and pose are at the same instant. One seeded Generator serves all scouts,
visited in sysid order, so a run is reproducible.

Deviation from the paper: the paper's FOV is a square of ``fov_cells`` cells on the policy's
grid; in the SITL the footprint follows the real altitude and half-angle (the policy-level FOV
remains a planning abstraction). A scout on the ground (or below 1 m) sees nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contracts.scenario import Scenario
from models.camera import Detection, MeasurementNoise, footprint_radius_m, simulate_clutter, simulate_detection

__all__ = ["Camera", "CameraFrame"]

_MIN_HEIGHT_M = 1.0


@dataclass(frozen=True)
class CameraFrame:
    """One scout's frame: where it looked and what it reported (``seen_ids`` is truth: referee only)."""

    t_s: float
    sysid: int
    center_e_m: float
    center_n_m: float
    radius_m: float
    seen_ids: tuple[int, ...]  # live spots inside the footprint
    detections: tuple[Detection, ...]  # what goes over MAVLink (true and false detections alike)


class Camera:
    def __init__(self, scenario: Scenario, rng: np.random.Generator):
        self.cfg = scenario.scouts
        self.noise = MeasurementNoise.from_scenario(scenario)
        self.rng = rng
        self.n_frames = 0
        self.n_detections = 0
        self.n_clutter = 0

    def frame(self, t_s: float, sysid: int, scout_enu, dt_s: float, snapshot) -> CameraFrame:
        """Take a frame from ``scout_enu`` (height above ground in [2]) over ``snapshot``'s live spots."""
        p = np.asarray(scout_enu, dtype=float)
        h = float(p[2])
        if h < _MIN_HEIGHT_M:
            return CameraFrame(t_s, sysid, float(p[0]), float(p[1]), 0.0, (), ())
        radius = footprint_radius_m(h, self.cfg.camera_half_angle_deg)
        self.n_frames += 1
        seen, dets = [], []
        for spot in snapshot.spots:
            if math.hypot(spot.x_m - p[0], spot.y_m - p[1]) > radius:
                continue
            seen.append(spot.id)
            if self.rng.uniform() < self.cfg.detection_probability:
                dets.append(simulate_detection(spot, p, self.rng, self.noise, t_s=t_s, scout_sysid=sysid))
        n_false = self.rng.poisson(self.cfg.clutter_rate_per_s * dt_s) if self.cfg.clutter_rate_per_s > 0 else 0
        for _ in range(n_false):
            dets.append(simulate_clutter(p, radius, self.rng, self.noise, t_s=t_s, scout_sysid=sysid))
        self.n_detections += len(dets)
        self.n_clutter += n_false
        return CameraFrame(t_s, sysid, float(p[0]), float(p[1]), radius, tuple(seen), tuple(dets))
