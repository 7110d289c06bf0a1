"""What the companion knows of the vehicle: its autopilot, newest heartbeat and mode, position,
attitude, pre-arm checks, navigation reports and the status texts not yet read.

`VehicleView` only keeps what the session hands it (the session decides which messages count);
its properties answer from the newest of each. No I/O.
"""

from __future__ import annotations

from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.codec import (
    Attitude,
    CurrentMode,
    Heartbeat,
    LocalPositionNed,
    StatusText,
    VehicleState,
    vehicle_state,
)
from offboard.link.health import NavReports


class VehicleView:
    def __init__(self):
        self.autopilot: Autopilot | None = None
        self.heartbeat: Heartbeat | None = None
        self.current_mode: CurrentMode | None = None
        self.position: LocalPositionNed | None = None
        self.attitude: Attitude | None = None
        self.status_texts: list[StatusText] = []
        self.prearm_ok: bool | None = None  # SYS_STATUS pre-arm checks; None until reported
        self.nav = NavReports()  # estimator and GPS reports (link/health.py)
        self._state_cache: tuple | None = None  # (position, attitude, state)

    def on_sys_status(self, msg) -> None:
        """PX4 and ArduPilot report their pre-arm checks as the PREARM_CHECK sensor bit."""
        bit = codec.MAV_SYS_STATUS_PREARM_CHECK
        if getattr(msg, "onboard_control_sensors_present", 0) & bit:
            self.prearm_ok = bool(msg.onboard_control_sensors_health & bit)

    @property
    def mode(self) -> str:
        """The vehicle's mode from the newest of HEARTBEAT and CURRENT_MODE."""
        if self.heartbeat is None or self.autopilot is None:
            return "UNKNOWN"
        cm = self.current_mode
        custom = cm.custom_mode if cm is not None and cm.t_s > self.heartbeat.t_s else self.heartbeat.custom_mode
        return self.autopilot.mode_name(custom)

    @property
    def mode_source(self) -> str:
        """Which message `mode` comes from: "CURRENT_MODE" or "heartbeat"."""
        cm = self.current_mode
        return "CURRENT_MODE" if cm is not None and self.heartbeat and cm.t_s > self.heartbeat.t_s else "heartbeat"

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.armed)

    def heartbeat_age_s(self, now_s: float) -> float:
        return float("inf") if self.heartbeat is None else now_s - self.heartbeat.t_s

    def vehicle_state(self) -> VehicleState | None:
        if self.position is None or self.attitude is None:
            return None
        cached = self._state_cache
        if cached is not None and cached[0] is self.position and cached[1] is self.attitude:
            return cached[2]  # the loop asks more than once a period; the messages are immutable
        state = vehicle_state(self.position, self.attitude)
        self._state_cache = (self.position, self.attitude, state)
        return state

    def pop_status_texts(self) -> list[StatusText]:
        out, self.status_texts = self.status_texts, []
        return out
