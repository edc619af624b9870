"""Onboard autopilots of the SITL vehicles (ours, ArduPilot-like): pure Python over a
:class:`~sitl.autopilot.guidance.NavState`, no JSBSim import (``sitl.vehicles`` wires them)."""

from .copter import COPTER_DEFAULT_PARAMS, CopterAutopilot
from .guidance import NavState
from .plane import PLANE_DEFAULT_PARAMS, PlaneAutopilot

__all__ = [
    "CopterAutopilot",
    "COPTER_DEFAULT_PARAMS",
    "PlaneAutopilot",
    "PLANE_DEFAULT_PARAMS",
    "NavState",
]
