"""The two autopilots the plant imitates: their MAVLink numbers and how a state shows on the wire (no I/O).

The MAV_* enum values the vehicle uses, the modes of PX4 and ArduPilot Copter with the numbers
each puts in HEARTBEAT.custom_mode, and pure functions from a vehicle's state to the HEARTBEAT
and EXTENDED_SYS_STATE fields (base_mode, custom_mode, system_status, landed_state).
"""

from __future__ import annotations

import enum
import math

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_CMD
CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_RTL = 21, 22, 20
CMD_DO_SET_MODE, CMD_ARM_DISARM = 176, 400
FORCE_MAGIC = 21196
# MAV_STATE
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL = 0, 3, 4, 5
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_MODE_FLAG
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 4, 8, 16, 64, 128
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6


class Persona(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Mode(enum.Enum):
    POSCTL = "POSCTL"
    OFFBOARD = "OFFBOARD"
    LOITER = "AUTO.LOITER"
    TAKEOFF = "AUTO.TAKEOFF"
    LAND = "AUTO.LAND"
    RTL = "AUTO.RTL"
    STABILIZE = "STABILIZE"  # ArduPilot
    GUIDED = "GUIDED"
    AP_LOITER = "LOITER"
    AP_RTL = "RTL"
    AP_LAND = "LAND"
    AP_BRAKE = "BRAKE"


PX4_MODES = {
    Mode.POSCTL: (3, 0),
    Mode.OFFBOARD: (6, 0),
    Mode.TAKEOFF: (4, 2),
    Mode.LOITER: (4, 3),
    Mode.RTL: (4, 5),
    Mode.LAND: (4, 6),
}
PX4_MANUAL_MAINS = {1: "MANUAL", 2: "ALTCTL", 5: "ACRO", 7: "STABILIZED", 8: "RATTITUDE"}
ARDUPILOT_MODES = {
    Mode.STABILIZE: 0,
    Mode.GUIDED: 4,
    Mode.AP_LOITER: 5,
    Mode.AP_RTL: 6,
    Mode.AP_LAND: 9,
    Mode.AP_BRAKE: 17,
}
# base_mode flag sets: MANUAL for the pilot-driven modes, AUTO for the rest but STABILIZE
MANUAL_MODES = (Mode.POSCTL, Mode.STABILIZE, Mode.AP_LOITER)
AUTO_MODES = (
    Mode.OFFBOARD,
    Mode.LOITER,
    Mode.TAKEOFF,
    Mode.LAND,
    Mode.RTL,
    Mode.GUIDED,
    Mode.AP_RTL,
    Mode.AP_LAND,
    Mode.AP_BRAKE,
)


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4 custom_mode packing: main << 16 | sub << 24."""
    return (main << 16) | (sub << 24)


def mode_for_numbers(px4: bool, main: int, sub: int) -> Mode | None:
    """The mode DO_SET_MODE p2/p3 name (PX4: main/sub mode; ArduPilot: p2 = custom mode number)."""
    if px4:
        wanted = {
            (3, None): Mode.POSCTL,
            (6, None): Mode.OFFBOARD,
            (4, 2): Mode.TAKEOFF,
            (4, 3): Mode.LOITER,
            (4, 5): Mode.RTL,
            (4, 6): Mode.LAND,
        }
        return wanted.get((main, None)) or wanted.get((main, sub))
    return {v: k for k, v in ARDUPILOT_MODES.items()}.get(main)


def takeoff_altitude_m(px4: bool, p7: float, default_m: float, home_alt_m: float) -> float:
    """NAV_TAKEOFF's altitude above home from p7 (NaN: the default). PX4 takes p7 as AMSL, a value
    below home as relative (documented); ArduPilot takes it relative to home."""
    if not (isinstance(p7, (int, float)) and math.isfinite(p7)):
        return default_m
    if px4:
        return p7 - home_alt_m if p7 >= home_alt_m else p7
    return p7


def custom_mode(px4: bool, mode: Mode) -> int:
    if px4:
        return px4_custom_mode(*PX4_MODES[mode])
    return ARDUPILOT_MODES[mode]


def base_mode(px4: bool, mode: Mode, armed: bool) -> int:
    if px4 and mode is Mode.OFFBOARD:  # as PX4 reports it: 145 armed, 1 disarmed
        return FLAG_CUSTOM | (FLAG_STABILIZE | FLAG_ARMED if armed else 0)
    flags = FLAG_CUSTOM | FLAG_STABILIZE
    if mode in MANUAL_MODES:
        flags |= FLAG_MANUAL
    if mode not in (Mode.STABILIZE,):
        flags |= FLAG_GUIDED
    if mode in AUTO_MODES:
        flags |= FLAG_AUTO
    if armed:
        flags |= FLAG_ARMED
    return flags


def system_status(px4: bool, mode: Mode, armed: bool, failsafe: bool, on_ground: bool) -> int:
    if failsafe:
        return STATE_CRITICAL
    if px4 and mode is Mode.OFFBOARD and not armed:
        return STATE_UNINIT  # as PX4 reports it, disarmed in OFFBOARD
    return STATE_ACTIVE if (armed or not on_ground) else STATE_STANDBY


def landed_state(mode: Mode, armed: bool, on_ground: bool, guided_sub: str, rtl_landing: bool) -> int:
    if on_ground:
        takeoff = armed and (mode is Mode.TAKEOFF or guided_sub == "takeoff")
        return LANDED_TAKEOFF if takeoff else LANDED_ON_GROUND
    if mode in (Mode.LAND, Mode.AP_LAND) or (mode in (Mode.RTL, Mode.AP_RTL) and rtl_landing):
        return LANDED_LANDING
    if mode is Mode.TAKEOFF or (mode is Mode.GUIDED and guided_sub == "takeoff"):
        return LANDED_TAKEOFF
    return LANDED_IN_AIR
