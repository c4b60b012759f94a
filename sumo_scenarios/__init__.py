"""Cut-in scenarios: the definition (pure data), its files, the highway network and its SUMO inputs."""

from sumo_scenarios.files import ScenarioError, load_catalogue, load_scenario
from sumo_scenarios.network import (
    HighwaySpec,
    NetworkBuildError,
    build_cached_network,
    cache_directory,
    highway_network,
)
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid
from sumo_scenarios.sumo_inputs import ScenarioLayout, SumoInputs, scenario_layout, write_sumo_inputs

__all__ = [
    "Scenario",
    "TimeGrid",
    "Manoeuvre",
    "ScenarioError",
    "load_scenario",
    "load_catalogue",
    "HighwaySpec",
    "NetworkBuildError",
    "highway_network",
    "build_cached_network",
    "cache_directory",
    "ScenarioLayout",
    "SumoInputs",
    "scenario_layout",
    "write_sumo_inputs",
]
