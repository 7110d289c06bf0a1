"""Vehicle and scenario files: TOML -> frozen, validated dataclasses."""

from quadsim.spec.reader import SpecError, Section, load_toml
from quadsim.spec.vehicle import VehicleSpec, load_vehicle, parse_vehicle
from quadsim.spec.scenario import ScenarioSpec, load_scenario

__all__ = ["SpecError", "Section", "load_toml", "VehicleSpec", "load_vehicle", "parse_vehicle",
           "ScenarioSpec", "load_scenario"]
