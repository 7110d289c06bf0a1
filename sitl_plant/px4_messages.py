"""MAVLink messages real PX4 sends that pymavlink 2.4's dialects lack or keep elsewhere.

    EVENT (410)                   PX4 reports refusals and failsafes with events, not STATUSTEXT
    CURRENT_EVENT_SEQUENCE (411)  the newest event's sequence, broadcast at a low rate
    CURRENT_MODE (436)            the mode as it is now, broadcast at 0.5 Hz (in pymavlink's
                                  development/all dialects only; the plant encodes with ardupilotmega)

Written from the MAVLink message definitions (common/development XML). The CRC extras were
checked against frames captured from a real PX4 SIH (docs/sitl_plant.md): EVENT 160,
CURRENT_EVENT_SEQUENCE 106, CURRENT_MODE 193. `register(dialect)` lets a pymavlink dialect
(the plant's parser, a test client) decode them.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as _mav

MAVLINK_MSG_ID_EVENT = 410
MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE = 411
MAVLINK_MSG_ID_CURRENT_MODE = 436
EVENT_ARGUMENTS = 40


class _Message(_mav.MAVLink_message):
    """A fixed-layout message: subclasses give the wire order and struct; fields go by name."""

    id = 0
    msgname = ""
    fieldnames: list[str] = []
    ordered_fieldnames: list[str] = []
    fieldtypes: list[str] = []
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    orders: list[int] = []
    lengths: list[int] = []
    array_lengths: list[int] = []
    crc_extra = 0
    unpacker = struct.Struct("<")
    native_format = bytearray(b"<")
    instance_field = None
    instance_offset = -1

    def __init__(self, *values):
        cls = type(self)
        super().__init__(cls.id, cls.msgname)
        self._fieldnames = cls.fieldnames
        self._instance_field = cls.instance_field
        self._instance_offset = cls.instance_offset
        for name, value in zip(cls.fieldnames, values):
            setattr(self, name, value)

    def _wire_values(self) -> list:
        out = []
        for name in self.ordered_fieldnames:
            value = getattr(self, name)
            out.extend(value if isinstance(value, (list, tuple)) else [value])
        return out

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(*self._wire_values()), force_mavlink1=force_mavlink1)


class EventMessage(_Message):
    """EVENT: id (PX4's event hash), time, sequence, log levels (internal << 4 | external), arguments."""

    id = MAVLINK_MSG_ID_EVENT
    msgname = "EVENT"
    fieldnames = [
        "destination_component",
        "destination_system",
        "id",
        "event_time_boot_ms",
        "sequence",
        "log_levels",
        "arguments",
    ]
    ordered_fieldnames = [
        "id",
        "event_time_boot_ms",
        "sequence",
        "destination_component",
        "destination_system",
        "log_levels",
        "arguments",
    ]
    fieldtypes = ["uint8_t", "uint8_t", "uint32_t", "uint32_t", "uint16_t", "uint8_t", "uint8_t"]
    orders = [3, 4, 0, 1, 2, 5, 6]
    lengths = [1, 1, 1, 1, 1, 1, EVENT_ARGUMENTS]
    array_lengths = [0, 0, 0, 0, 0, 0, EVENT_ARGUMENTS]
    crc_extra = 160
    unpacker = struct.Struct("<IIHBBB40B")
    native_format = bytearray(b"<IIHBBBB")

    def __init__(
        self,
        destination_component,
        destination_system,
        id,
        event_time_boot_ms,
        sequence,  # noqa: A002
        log_levels,
        arguments,
    ):
        # the message id is a class attribute: the event's own id goes in a field of the same name
        super().__init__(
            destination_component, destination_system, id, event_time_boot_ms, sequence, log_levels, list(arguments)
        )
        self._event_id = id

    def get_msgId(self) -> int:  # the field "id" shadows the message id pymavlink reads
        return MAVLINK_MSG_ID_EVENT

    def _wire_values(self) -> list:
        return [
            self._event_id,
            self.event_time_boot_ms,
            self.sequence,
            self.destination_component,
            self.destination_system,
            self.log_levels,
            *self.arguments,
        ]


class CurrentEventSequenceMessage(_Message):
    id = MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE
    msgname = "CURRENT_EVENT_SEQUENCE"
    fieldnames = ["sequence", "flags"]
    ordered_fieldnames = ["sequence", "flags"]
    fieldtypes = ["uint16_t", "uint8_t"]
    orders = [0, 1]
    lengths = [1, 1]
    array_lengths = [0, 0]
    crc_extra = 106
    unpacker = struct.Struct("<HB")
    native_format = bytearray(b"<HB")


class CurrentModeMessage(_Message):
    id = MAVLINK_MSG_ID_CURRENT_MODE
    msgname = "CURRENT_MODE"
    fieldnames = ["standard_mode", "custom_mode", "intended_custom_mode"]
    ordered_fieldnames = ["custom_mode", "intended_custom_mode", "standard_mode"]
    fieldtypes = ["uint8_t", "uint32_t", "uint32_t"]
    orders = [2, 0, 1]
    lengths = [1, 1, 1]
    array_lengths = [0, 0, 0]
    crc_extra = 193
    unpacker = struct.Struct("<IIB")
    native_format = bytearray(b"<IIB")


MESSAGES = (EventMessage, CurrentEventSequenceMessage, CurrentModeMessage)


def register(dialect) -> None:
    """Let a pymavlink dialect module decode these messages (its parser looks them up by id)."""
    for cls in MESSAGES:
        dialect.mavlink_map.setdefault(cls.id, cls)
