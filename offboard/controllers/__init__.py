"""NMPC variants over a pluggable solver (see stack.py for how the five differ)."""

from offboard.controllers.contract import ControlStackLike, StackWrapper
from offboard.controllers.nmpc import Fallback, Nmpc, NmpcOutput
from offboard.controllers.ocp import OcpParams, OcpSolution, OcpSolver, OcpSpec
from offboard.controllers.stack import ALL_CONTROLLERS, FLIGHT_CONTROLLERS, ControllerKind, ControlStack, ControlStep

__all__ = [
    "Fallback",
    "Nmpc",
    "NmpcOutput",
    "OcpParams",
    "OcpSolution",
    "OcpSolver",
    "OcpSpec",
    "ALL_CONTROLLERS",
    "FLIGHT_CONTROLLERS",
    "ControllerKind",
    "ControlStack",
    "ControlStep",
    "ControlStackLike",
    "StackWrapper",
]
