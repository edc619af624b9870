"""Firespot state estimation: the camera measurement contract, an EKF per fire (filterpy), a
multi-target tracker, and closed-form covariance forecasts for the planner (docs/ESTIMATORS.md).

Independent of MAVLink, Zenoh and mission code; the fire's motion comes from models.fire.
"""

from models.camera import (
    Detection,
    MeasurementNoise,
    initial_state_from_detection,
    simulate_clutter,
    simulate_detection,
    simulate_scan,
)

from .ekf import FirespotEKF
from .process import ProcessNoise, forecast
from .track import Track
from .tracker import FirespotTracker, TrackerConfig

__all__ = [
    "Detection",
    "MeasurementNoise",
    "ProcessNoise",
    "simulate_detection",
    "simulate_clutter",
    "simulate_scan",
    "initial_state_from_detection",
    "FirespotEKF",
    "FirespotTracker",
    "TrackerConfig",
    "Track",
    "forecast",
]
