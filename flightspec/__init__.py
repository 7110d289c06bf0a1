"""What both programs agree on: the user's vehicle and scenario files (TOML -> frozen, validated
dataclasses, and CSV trajectories), the references and disturbance profiles they generate, the
autopilot response model, MAVLink signing, and the ROS 2 wire conventions both publish with
(`flightspec.ros2`). Shared on purpose so the companion (`offboard`) and the simulated vehicle
(`sitl_plant`) interpret a file, and write a ROS 2 message, identically; neither imports the other."""

from flightspec.reader import Section, SpecError, load_toml
from flightspec.scenario import ScenarioSpec, load_scenario
from flightspec.vehicle import VehicleSpec, load_vehicle, parse_vehicle

__all__ = [
    "SpecError",
    "Section",
    "load_toml",
    "VehicleSpec",
    "load_vehicle",
    "parse_vehicle",
    "ScenarioSpec",
    "load_scenario",
]
