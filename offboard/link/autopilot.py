"""Autopilots the companion can fly with, and their custom-mode tables.

`Autopilot.from_heartbeat` tells PX4 from ArduPilot; the enum then names the modes the loop
uses (tracking, hold, land), decodes a heartbeat's custom_mode to a name and builds the
DO_SET_MODE parameters for a mode name. Pure: no I/O, no state.
"""

from __future__ import annotations

import enum

from offboard.link import codec
from offboard.link.codec import Heartbeat

# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
PX4_AUTO_MAIN = 4

# ArduPilot Copter: custom_mode is the mode number
ARDUPILOT_COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "FLIP": 14,
    "AUTOTUNE": 15,
    "POSHOLD": 16,
    "BRAKE": 17,
    "THROW": 18,
    "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20,
    "SMART_RTL": 21,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Autopilot(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"

    @classmethod
    def from_heartbeat(cls, hb: Heartbeat) -> Autopilot | None:
        return {codec.MAV_AUTOPILOT_PX4: cls.PX4, codec.MAV_AUTOPILOT_ARDUPILOTMEGA: cls.ARDUPILOT}.get(hb.autopilot)

    @property
    def tracking_mode(self) -> str:
        """The mode in which the vehicle follows companion velocity setpoints."""
        return "OFFBOARD" if self is Autopilot.PX4 else "GUIDED"

    @property
    def hold_mode(self) -> str:
        """Where the vehicle holds without a pilot: Copter's LOITER needs RC throttle (without it,
        it descends at 2.5 m/s), so ArduPilot holds in GUIDED at zero velocity."""
        return "AUTO.LOITER" if self is Autopilot.PX4 else "GUIDED"

    @property
    def land_mode(self) -> str:
        return "AUTO.LAND" if self is Autopilot.PX4 else "LAND"

    def mode_name(self, custom_mode: int) -> str:
        if self is Autopilot.PX4:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            for name, (m, s) in PX4_MODES.items():
                if m == main and (s == sub or m != PX4_AUTO_MAIN):
                    return name
            return f"PX4({main},{sub})"
        for name, number in ARDUPILOT_COPTER_MODES.items():
            if number == custom_mode:
                return name
        return f"MODE({custom_mode})"

    def set_mode_params(self, name: str, armed: bool) -> tuple[float, float, float]:
        """DO_SET_MODE params 1-3: base-mode flags, then the autopilot's custom mode."""
        flags = codec.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (codec.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        if self is Autopilot.PX4:
            if name not in PX4_MODES:
                raise ValueError(f"unknown PX4 mode {name!r}")
            main, sub = PX4_MODES[name]
            return float(flags), float(main), float(sub)
        if name not in ARDUPILOT_COPTER_MODES:
            raise ValueError(f"unknown ArduPilot Copter mode {name!r}")
        return float(flags), float(ARDUPILOT_COPTER_MODES[name]), 0.0
