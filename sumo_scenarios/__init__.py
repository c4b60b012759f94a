"""Cut-in scenarios: the definition (pure data), its files, and (later) its SUMO inputs."""

from sumo_scenarios.files import ScenarioError, load_catalogue, load_scenario
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid

__all__ = ["Scenario", "TimeGrid", "Manoeuvre", "ScenarioError", "load_scenario", "load_catalogue"]
