"""What the session sends to the vehicle: commands, stream requests, setpoints, the scenario time.

Everything is addressed to the vehicle `Peers` locked onto (RuntimeError before there is one,
except the scenario time, which is broadcast); time_boot_ms counts from when the session opened.
"""

from __future__ import annotations

from offboard.link import codec
from offboard.link.commands import CommandRequest
from offboard.link.peers import Peers
from offboard.link.vehicle import VehicleView


class Outbox:
    """Builds and sends on `connection`; `opened(t_s)` starts the boot clock."""

    def __init__(self, connection, clock, peers: Peers, vehicle: VehicleView):
        self.connection = connection
        self.clock = clock
        self.peers = peers
        self.vehicle = vehicle
        self.t_open_s: float | None = None

    def opened(self, t_s: float) -> None:
        self.t_open_s = t_s

    def target(self) -> tuple[int, int]:
        if self.peers.target_system is None:
            raise RuntimeError("no vehicle yet: call wait_for_vehicle() first")
        return self.peers.target_system, self.peers.target_component

    def _boot_ms(self) -> int:
        return int((self.clock.now() - (self.t_open_s or 0.0)) * 1000)

    def command_long(self, req: CommandRequest, confirmation: int = 0) -> None:
        sysid, compid = self.target()
        ap = self.vehicle.autopilot.value if self.vehicle.autopilot else None
        self.connection.send(codec.build_command_long(sysid, compid, req.command, req.params, confirmation, ap))

    def request_data_stream(self, group: int, rate_hz: float) -> None:
        sysid, compid = self.target()
        self.connection.send(codec.build_request_data_stream(sysid, compid, group, rate_hz))

    def scenario_time(self, t_s: float) -> None:
        self.connection.send(codec.build_scenario_time(t_s, self._boot_ms()))

    def setpoint(self, sp) -> None:
        sysid, compid = self.target()
        self.connection.send(codec.build_setpoint(sp, sysid, compid, self._boot_ms()))
