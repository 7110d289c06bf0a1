"""What the companion knows of the vehicle: its autopilot, newest heartbeat and mode, position,
attitude, pre-arm checks, navigation reports and the status texts not yet read.

`VehicleView` only keeps what the session hands it (the session decides which messages count);
its properties answer from the newest of each. No I/O.

Times: a state is timed by the autopilot's own stamps (time_boot_ms of LOCAL_POSITION_NED and
ATTITUDE) mapped onto our clock by `to_local` (the TIMESYNC offset, timesync.py), so one that
waited in the socket while we did not run is as old as it is. Never later than its arrival (the
offset is known to a fraction of the round trip) and only while the mapping is plausible (a stamp
older than its arrival by more than STAMP_PLAUSIBLE_S means the vehicle rebooted or its clock is
another base): otherwise, and where no TIMESYNC answer exists, the arrival time (`stamped` False).

`heard_since(t)`: the vehicle's mode as shown by a HEARTBEAT or CURRENT_MODE received after t
(after a gap in our loop, the mode is known only from those read after the socket was drained).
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

STAMP_PLAUSIBLE_S = 30.0  # a mapped stamp older than its arrival by more: the mapping is not this vehicle's clock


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
        self._state_cache: tuple | None = None  # (position, attitude, offset, state)
        self.to_local = lambda time_boot_ms: None  # time_boot_ms -> our clock (s), None when unknown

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

    def heard_since(self, t_s: float) -> tuple[str, str, float] | None:
        """(mode, "HEARTBEAT" or "CURRENT_MODE", receive time) of the newest of them received after t_s."""
        if self.autopilot is None:
            return None
        seen = []
        if self.heartbeat is not None and self.heartbeat.t_s > t_s:
            seen.append((self.heartbeat.t_s, "HEARTBEAT", self.heartbeat.custom_mode))
        cm = self.current_mode
        if cm is not None and cm.t_s > t_s:
            seen.append((cm.t_s, "CURRENT_MODE", cm.custom_mode))
        if not seen:
            return None
        t, source, custom = max(seen)
        return self.autopilot.mode_name(custom), source, t

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.armed)

    def heartbeat_age_s(self, now_s: float) -> float:
        return float("inf") if self.heartbeat is None else now_s - self.heartbeat.t_s

    def vehicle_state(self) -> VehicleState | None:
        if self.position is None or self.attitude is None:
            return None
        pos, att = self.position, self.attitude
        times = self._stamp(pos.t_s, pos.time_boot_ms), self._stamp(att.t_s, att.time_boot_ms)
        cached = self._state_cache
        if cached is not None and cached[0] is pos and cached[1] is att and cached[2] == times:
            return cached[3]  # the loop asks more than once a period; the messages are immutable
        state = vehicle_state(pos, att, None if None in times else times)
        self._state_cache = (pos, att, times, state)
        return state

    def _stamp(self, arrival_s: float, time_boot_ms: int) -> float | None:
        t = self.to_local(time_boot_ms)
        if t is None or not arrival_s - STAMP_PLAUSIBLE_S <= t:
            return None
        return min(t, arrival_s)

    def pop_status_texts(self) -> list[StatusText]:
        out, self.status_texts = self.status_texts, []
        return out
