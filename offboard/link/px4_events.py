"""PX4 events (MAVLink EVENT, id 410) as text: the ones a companion meets, decoded from a fixed table.

PX4 reports refusals, failsafes and landings as EVENT messages, not STATUSTEXT. An event carries
a 32-bit id (upper 8 bits: the component namespace, 1 = PX4's "px4" namespace; lower 24 bits:
a hash of the event's name) and up to 40 bytes of packed little-endian arguments; the text lives
in PX4's events metadata (`all_events.json`, built with the firmware). The table below holds the
events this project has met or can provoke on a real PX4 (main, 1.17-dev), with PX4's own
message template ({1}, {2} ... number the arguments from 1) and argument types; enum arguments
are named where the enum is small and stable. Any other event is shown by id and its raw
argument bytes, so nothing is silently lost.

Pure functions: no I/O.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

PX4_NAMESPACE = 1

_ARM_DISARM_REASON = {
    1: "stick gesture",
    2: "RC switch",
    3: "internal command",
    4: "external command",
    5: "mission start",
    6: "landing",
    7: "preflight inaction",
    8: "kill switch",
    13: "RC button",
    14: "failsafe",
}
_FAILSAFE_ACTION = {
    0: "",
    1: "warning",
    2: "Position mode",
    3: "Altitude mode",
    4: "Stabilized mode",
    5: "Hold",
    6: "RTL",
    7: "Land",
    8: "Descend",
    9: "disarm",
    10: "terminate",
}
_FAILSAFE_CAUSE = {
    0: "",
    1: "Manual control loss",
    2: "GCS connection loss",
    3: "Low battery level",
    4: "Critical battery level",
    5: "Emergency battery level",
    6: "Remaining flight time low",
}
_NAVIGATION_MODE = {
    0: "Manual",
    1: "Altitude control",
    2: "Position control",
    3: "Mission",
    4: "Hold",
    5: "RTL",
    6: "Acro",
    7: "Offboard",
    8: "Stabilized",
    10: "Takeoff",
    11: "Land",
    12: "Follow Target",
    13: "Precision Landing",
    14: "Orbit",
}

# argument type -> (struct code, names for enum values or None)
_TYPES = {
    "uint8_t": ("B", None),
    "int8_t": ("b", None),
    "uint16_t": ("H", None),
    "int16_t": ("h", None),
    "uint32_t": ("I", None),
    "int32_t": ("i", None),
    "float": ("f", None),
    "arm_disarm_reason": ("B", _ARM_DISARM_REASON),
    "failsafe_action": ("B", _FAILSAFE_ACTION),
    "failsafe_cause": ("B", _FAILSAFE_CAUSE),
    "navigation_mode": ("B", _NAVIGATION_MODE),
}


@dataclass(frozen=True)
class EventKind:
    name: str
    template: str
    args: tuple[str, ...] = ()


# sub-id (lower 24 bits, px4 namespace) -> what PX4's metadata says about it
PX4_EVENTS: dict[int, EventKind] = {
    9844908: EventKind("commander_landing_detected", "Landing detected"),
    4277609: EventKind("commander_takeoff_detected", "Takeoff detected"),
    9489139: EventKind("commander_armed_by", "Armed by {1}", ("arm_disarm_reason",)),
    16017271: EventKind("commander_disarmed_by", "Disarmed by {1}", ("arm_disarm_reason",)),
    9091509: EventKind("commander_disarm_denied_not_landed", "Disarming denied: not landed"),
    133277: EventKind("commander_arm_denied_resolve_failures", "Arming denied: Resolve system health failures first"),
    14605264: EventKind(
        "commander_failsafe_enter_generic", "Failsafe activated: switching to {2}", ("uint32_t", "failsafe_action")
    ),
    4502496: EventKind(
        "commander_failsafe_enter_generic_hold",
        "Failsafe activated: switching to {2} in {3} seconds",
        ("uint32_t", "failsafe_action", "uint16_t"),
    ),
    12770418: EventKind(
        "commander_failsafe_enter_autopilot_disengaged",
        "Failsafe activated: Autopilot disengaged, switching to {2}",
        ("uint32_t", "failsafe_action"),
    ),
    8557551: EventKind("commander_failsafe_enter_warn", "Failsafe warning: {2}", ("uint32_t", "failsafe_cause")),
    10503063: EventKind(
        "commander_modeswitch_not_avail",
        "Switching to mode '{2}' is currently not possible",
        ("uint32_t", "navigation_mode"),
    ),
    2768743: EventKind("commander_unsupported_main_mode", "Unsupported main mode"),
    3092229: EventKind("commander_unsupported_auto_mode", "Unsupported auto mode"),
    10155243: EventKind("commander_unsupported_base_mode", "Unsupported base mode"),
    3322590: EventKind("commander_landing_current_pos", "Landing at current position"),
    185258: EventKind("rtl_land_at_destination", "RTL: land at destination"),
    16725343: EventKind("rtl_completed_loiter", "RTL: completed, loitering"),
    3878855: EventKind("navigator_takeoff_default_alt", "Using default takeoff altitude: {1:.2m}", ("float",)),
    # arming checks: arguments (modes affected, health component), text only
    3087815: EventKind("check_modes_offboard_signal", "Preflight: No offboard signal"),
    377561: EventKind("check_modes_mission", "Preflight: No valid mission available"),
    453929: EventKind("check_modes_manual_control", "Preflight: No manual control input"),
    6801787: EventKind("check_rc_dl_no_dllink", "Preflight: No connection to the ground control station"),
    # the summaries a GCS turns into its arming-check panel (bit fields; shown by name only)
    11047904: EventKind("commander_arming_check_summary", "Arming check summary"),
    1914663: EventKind("commander_health_summary", "Health report summary"),
}

_PLACEHOLDER = re.compile(r"\{(\d+)(?::[^}]*)?\}")


def decode_arguments(types: tuple[str, ...], raw: bytes) -> list:
    """Unpack the packed little-endian arguments in order; enum values become their names."""
    out, offset = [], 0
    for t in types:
        code, names = _TYPES[t]
        size = struct.calcsize("<" + code)
        (value,) = struct.unpack_from("<" + code, raw.ljust(offset + size, b"\0"), offset)
        offset += size
        if names is not None:
            value = names.get(value, str(value))
        elif code == "f":
            value = round(value, 2)
        out.append(value)
    return out


def event_text(event_id: int, raw_args: bytes) -> str:
    """The text PX4 would show for an event, or "event <ns>/<sub-id> args <hex>" for one not in the table."""
    namespace, sub_id = event_id >> 24, event_id & 0xFFFFFF
    kind = PX4_EVENTS.get(sub_id) if namespace == PX4_NAMESPACE else None
    if kind is None:
        shown = bytes(raw_args).rstrip(b"\0").hex()
        return f"event {namespace}/{sub_id}" + (f" args {shown}" if shown else "")
    args = decode_arguments(kind.args, bytes(raw_args))

    def fill(match):
        i = int(match.group(1)) - 1
        return str(args[i]) if 0 <= i < len(args) else match.group(0)

    return _PLACEHOLDER.sub(fill, kind.template)
