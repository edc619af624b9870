"""Simulation side: the fire world model, scenarios, JSBSim vehicles, autopilots, MAVLink
endpoints, camera model and referee. Importing this package does not import JSBSim."""

from contracts.scenario import Scenario, ScenarioError, load_scenario, shipped_scenarios
from models.world import DropFootprint, FireWorld, WorldSnapshot

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "shipped_scenarios",
    "FireWorld",
    "DropFootprint",
    "WorldSnapshot",
]
