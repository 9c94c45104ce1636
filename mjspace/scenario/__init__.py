"""Scenarios as data: the settings records, their TOML form (with the checker) and the references."""

from .settings import ControllerSettings, ModelSettings, PlantOverrides, Scenario, Trajectory
from .toml_io import load_scenario, scenario_names, scenario_to_toml, with_overrides

__all__ = [
    "Scenario",
    "Trajectory",
    "ControllerSettings",
    "ModelSettings",
    "PlantOverrides",
    "load_scenario",
    "scenario_names",
    "scenario_to_toml",
    "with_overrides",
]
