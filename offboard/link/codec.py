"""MAVLink messages <-> typed values: pure functions, no sockets, no clocks.

Decoding takes pymavlink message objects (anything with get_type() and the fields) plus
the local receive time, and returns frozen dataclasses in MAVLink's own frames (NED, FRD);
`vehicle_state` turns the newest position and attitude into the model's eta/nu through
offboard.frames. Building returns pymavlink message objects ready for `mav.send`.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402  (common + ArduPilot)

from offboard.frames import VelocitySetpoint, model_state_from_ned  # noqa: E402
from offboard.link import px4_events  # noqa: E402

MAV_TYPE_ONBOARD_CONTROLLER = mavlink.MAV_TYPE_ONBOARD_CONTROLLER  # 18
MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS  # 6
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID  # 8
MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4  # 12
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # 3
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
MAV_COMP_ID_AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1: the vehicle's autopilot
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
MAV_SYS_STATUS_PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK  # SYS_STATUS sensor bit: pre-arm checks

MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE  # 176
MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF  # 22
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND  # 21
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE  # 512

MSG_ID_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 32
MSG_ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE  # 30
MSG_ID_TIMESYNC = mavlink.MAVLINK_MSG_ID_TIMESYNC  # 111
# navigation health (offboard/link/health.py reads them): PX4 sends ESTIMATOR_STATUS, ArduPilot
# EKF_STATUS_REPORT, both GPS_RAW_INT
MSG_ID_GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT  # 24
MSG_ID_EKF_STATUS_REPORT = mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT  # 193
MSG_ID_ESTIMATOR_STATUS = mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS  # 230
# Streams a PX4 sends on the onboard link that the companion does not read (decode() returns
# None for them): `offboard run --quiet-streams` stops them on its link, ~170 of ~300 messages/s
# fewer to parse here and to build at a simulated vehicle.
UNREAD_STREAMS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_ODOMETRY,
    mavlink.MAVLINK_MSG_ID_ALTITUDE,
    mavlink.MAVLINK_MSG_ID_VFR_HUD,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
)

# ArduPilot's legacy stream groups (REQUEST_DATA_STREAM), for when SET_MESSAGE_INTERVAL is refused:
# the group that carries each message the controller needs (ArduPilot's GCS_MAVLink stream tables)
DATA_STREAM_OF_MESSAGE = {
    MSG_ID_LOCAL_POSITION_NED: mavlink.MAV_DATA_STREAM_POSITION,  # 6
    MSG_ID_ATTITUDE: mavlink.MAV_DATA_STREAM_EXTRA1,  # 10
    MSG_ID_GPS_RAW_INT: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,  # 2
    MSG_ID_EKF_STATUS_REPORT: mavlink.MAV_DATA_STREAM_EXTRA3,  # 12
}

# vehicle types that are not vehicles (their heartbeats are ignored when looking for one)
NON_VEHICLE_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
    }
)


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry else str(result)


def message_name(msg_id: int) -> str:
    cls = mavlink.mavlink_map.get(msg_id)
    if cls is not None:
        return cls.msgname
    return _EXTRA_FIELDS[msg_id][0] if msg_id in _EXTRA_FIELDS else f"message {msg_id}"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry else str(command)


# --- decoded messages ----------------------------------------------------------------------


@dataclass(frozen=True)
class Heartbeat:
    t_s: float  # local receive time (loop clock)
    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def is_vehicle(self) -> bool:
        return self.autopilot != MAV_AUTOPILOT_INVALID and self.mav_type not in NON_VEHICLE_TYPES


@dataclass(frozen=True)
class LocalPositionNed:
    t_s: float
    sysid: int
    time_boot_ms: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


@dataclass(frozen=True)
class Attitude:
    t_s: float
    sysid: int
    time_boot_ms: int
    roll_rad: float
    pitch_rad: float
    yaw_ned_rad: float
    yaw_rate_ned_rad_s: float  # ATTITUDE.yawspeed: body z rate, ~ heading rate when level


@dataclass(frozen=True)
class CommandAck:
    t_s: float
    sysid: int
    command: int
    result: int


@dataclass(frozen=True)
class StatusText:
    t_s: float
    sysid: int
    severity: int
    text: str


@dataclass(frozen=True)
class CurrentMode:
    """CURRENT_MODE (436): PX4 announces a mode switch here at once, the 1 Hz HEARTBEAT up to 2 s later."""

    t_s: float
    sysid: int
    custom_mode: int
    intended_custom_mode: int
    standard_mode: int


@dataclass(frozen=True)
class TimeSync:
    t_s: float
    sysid: int
    tc1_ns: int
    ts1_ns: int


@dataclass(frozen=True)
class EstimatorStatus:
    """PX4's ESTIMATOR_STATUS (230): which outputs its EKF holds valid (ESTIMATOR_STATUS_FLAGS) and
    its 1-sigma position accuracies (metres)."""

    t_s: float
    sysid: int
    flags: int
    pos_horiz_accuracy_m: float
    pos_vert_accuracy_m: float


@dataclass(frozen=True)
class EkfStatusReport:
    """ArduPilot's EKF_STATUS_REPORT (193): EKF_STATUS_FLAGS and the innovation test ratios ArduPilot
    puts in the *_variance fields (1.0: the EKF rejects the measurement)."""

    t_s: float
    sysid: int
    flags: int
    velocity_variance: float
    pos_horiz_variance: float
    pos_vert_variance: float


@dataclass(frozen=True)
class GpsRawInt:
    """GPS_RAW_INT (24): the receiver's fix (GPS_FIX_TYPE: 0/1 none, 2 2D, 3 3D, 4+ DGPS/RTK)."""

    t_s: float
    sysid: int
    fix_type: int
    satellites_visible: int  # 255: unknown
    eph: int  # HDOP x 100, 65535 unknown
    h_acc_mm: int | None  # MAVLink 2 extension; None when not sent


Decoded = (
    Heartbeat
    | LocalPositionNed
    | Attitude
    | CommandAck
    | StatusText
    | CurrentMode
    | TimeSync
    | EstimatorStatus
    | EkfStatusReport
    | GpsRawInt
)


# --- messages newer than pymavlink's dialect ---------------------------------------------------
# pymavlink hands frames of ids it does not know over as UNKNOWN_<id> with the raw frame and no CRC
# check. These are the ones the companion reads, with their fields in wire order (MAVLink sorts
# fields by size), from which the CRC_EXTRA seed is computed as the MAVLink generator does.

_EXTRA_FIELDS = {
    410: (
        "EVENT",
        (
            ("uint32_t", "id", 0),
            ("uint32_t", "event_time_boot_ms", 0),
            ("uint16_t", "sequence", 0),
            ("uint8_t", "destination_component", 0),
            ("uint8_t", "destination_system", 0),
            ("uint8_t", "log_levels", 0),
            ("uint8_t", "arguments", 40),
        ),
        "<IIHBBB40s",
    ),
    436: (
        "CURRENT_MODE",
        (("uint32_t", "custom_mode", 0), ("uint32_t", "intended_custom_mode", 0), ("uint8_t", "standard_mode", 0)),
        "<IIB",
    ),
}
MSG_ID_EVENT, MSG_ID_CURRENT_MODE = 410, 436
MAVLINK2_MAGIC, MAVLINK2_HEADER_LEN, MAVLINK2_SIGNATURE_LEN = 0xFD, 10, 13


def crc_extra(name: str, fields) -> int:
    """The MAVLink CRC_EXTRA seed of a message from its name and (type, name, array length) wire fields."""
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc((name + " ").encode())
    for type_name, field_name, array_len in fields:
        crc.accumulate_str(type_name + " ")
        crc.accumulate_str(field_name + " ")
        if array_len:
            crc.accumulate(bytes([array_len]))
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


EXTRA_CRC = {msg_id: crc_extra(name, fields) for msg_id, (name, fields, _) in _EXTRA_FIELDS.items()}


def parse_extra_frame(frame: bytes) -> tuple[int, tuple] | None:
    """A MAVLink 2 frame of an id in _EXTRA_FIELDS -> (msg id, unpacked fields), or None when it is not
    one, is truncated or fails its CRC."""
    from pymavlink.generator.mavcrc import x25crc

    frame = bytes(frame)
    if len(frame) < MAVLINK2_HEADER_LEN + 2 or frame[0] != MAVLINK2_MAGIC:
        return None
    length = frame[1]
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    if msg_id not in _EXTRA_FIELDS or len(frame) < MAVLINK2_HEADER_LEN + length + 2:
        return None
    end = MAVLINK2_HEADER_LEN + length
    crc = x25crc(frame[1:end] + bytes([EXTRA_CRC[msg_id]]))
    if crc.crc != int.from_bytes(frame[end : end + 2], "little"):
        return None
    layout = _EXTRA_FIELDS[msg_id][2]
    payload = frame[MAVLINK2_HEADER_LEN:end].ljust(struct.calcsize(layout), b"\0")  # MAVLink 2 trims zeros
    return msg_id, struct.unpack_from(layout, payload)


def _decode_extra(msg, t_s: float) -> Decoded | None:
    parsed = parse_extra_frame(getattr(msg, "data", b""))
    if parsed is None:
        return None
    msg_id, f = parsed
    src = msg.get_srcSystem() if msg.get_srcSystem() else bytes(msg.data)[5]
    if msg_id == MSG_ID_EVENT:
        event_id, _boot_ms, _seq, _dst_comp, _dst_sys, log_levels, args = f
        return StatusText(t_s, src, log_levels & 0x0F, px4_events.event_text(event_id, args))
    custom_mode, intended, standard = f
    return CurrentMode(t_s, src, custom_mode, intended, standard)


def decode(msg, t_s: float) -> Decoded | None:
    """A pymavlink message -> typed value, or None for types the companion ignores."""
    kind = msg.get_type()
    src = msg.get_srcSystem()
    if kind == "HEARTBEAT":
        return Heartbeat(
            t_s, src, msg.get_srcComponent(), msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status
        )
    if kind == "LOCAL_POSITION_NED":
        return LocalPositionNed(t_s, src, msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
    if kind == "ATTITUDE":
        return Attitude(t_s, src, msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.yawspeed)
    if kind == "COMMAND_ACK":
        return CommandAck(t_s, src, msg.command, msg.result)
    if kind == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        return StatusText(t_s, src, msg.severity, text.rstrip("\x00"))
    if kind == "TIMESYNC":
        return TimeSync(t_s, src, msg.tc1, msg.ts1)
    if kind == "ESTIMATOR_STATUS":
        return EstimatorStatus(t_s, src, msg.flags, msg.pos_horiz_accuracy, msg.pos_vert_accuracy)
    if kind == "EKF_STATUS_REPORT":
        return EkfStatusReport(
            t_s, src, msg.flags, msg.velocity_variance, msg.pos_horiz_variance, msg.pos_vert_variance
        )
    if kind == "GPS_RAW_INT":
        h_acc = getattr(msg, "h_acc", 0)  # 0 when the sender left the extension out
        return GpsRawInt(t_s, src, msg.fix_type, msg.satellites_visible, msg.eph, h_acc or None)
    if kind.startswith("UNKNOWN_"):
        return _decode_extra(msg, t_s)
    return None


@dataclass(frozen=True)
class VehicleState:
    """The model's state from the newest LOCAL_POSITION_NED and ATTITUDE.

    eta = [x_east_m, y_north_m, z_up_m, psi_enu_rad], nu = [u_l, u_m, u_n, omega] (FLU)."""

    eta: np.ndarray
    nu: np.ndarray
    position_t_s: float
    attitude_t_s: float
    stamped: bool = False  # the times are the autopilot's (time_boot_ms via TIMESYNC), not arrival times

    @property
    def t_s(self) -> float:
        """When the older of its two sources was true (stamped) or arrived: the state is no fresher."""
        return min(self.position_t_s, self.attitude_t_s)

    def age_s(self, now_s: float) -> float:
        return now_s - self.t_s

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.eta).all() and np.isfinite(self.nu).all())


def vehicle_state(
    position: LocalPositionNed, attitude: Attitude, times: tuple[float, float] | None = None
) -> VehicleState:
    """`times`: (position, attitude) times on our clock from the autopilot's time_boot_ms; None: arrival."""
    eta, nu = model_state_from_ned(
        position.pos_ned_m, position.vel_ned_m_s, attitude.yaw_ned_rad, attitude.yaw_rate_ned_rad_s
    )
    if times is None:
        return VehicleState(eta, nu, position.t_s, attitude.t_s)
    return VehicleState(eta, nu, times[0], times[1], stamped=True)


# --- messages the companion sends ------------------------------------------------------------


def build_heartbeat():
    """The companion's own 1 Hz HEARTBEAT: an onboard controller, not an autopilot."""
    return mavlink.MAVLink_heartbeat_message(
        MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
    )


def build_setpoint(sp: VelocitySetpoint, target_system: int, target_component: int, time_boot_ms: int):
    """SET_POSITION_TARGET_LOCAL_NED carrying velocity + yaw rate; refuses non-finite values."""
    if not all(math.isfinite(v) for v in sp.values):
        raise ValueError(f"refusing to build a non-finite setpoint {sp.values}")
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        target_system,
        target_component,
        sp.coordinate_frame,
        sp.type_mask,
        0.0,
        0.0,
        0.0,
        sp.vx_m_s,
        sp.vy_m_s,
        sp.vz_m_s,
        0.0,
        0.0,
        0.0,
        0.0,
        sp.yaw_rate_rad_s,
    )


SCENARIO_TIME_NAME = "scn_t"  # must match sitl_plant.loop.SCENARIO_TIME_NAME (tests/unit/link check it)


def build_scenario_time(t_s: float, time_boot_ms: int):
    """NAMED_VALUE_FLOAT scn_t: the companion's scenario time (s), so a simulated vehicle shares t = 0."""
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"scenario time must be finite and >= 0, got {t_s}")
    return mavlink.MAVLink_named_value_float_message(
        int(time_boot_ms) & 0xFFFFFFFF, SCENARIO_TIME_NAME.encode(), float(t_s)
    )


# COMMAND_LONG params an autopilot reads NaN as "unchanged / default" in (1-based). Everywhere else an
# unused param is 0: ArduPilot does arithmetic on params it does not document as used (SET_MESSAGE_INTERVAL's
# param3 is tested with is_zero(); a NaN there aborts its SITL on the floating-point trap), and PX4 reads 0
# the same as NaN in all of them except a yaw, where 0 would mean "turn north".
NAN_MEANS_UNCHANGED: dict[tuple[str, int], frozenset[int]] = {
    ("px4", MAV_CMD_NAV_TAKEOFF): frozenset({4}),  # yaw
    ("px4", MAV_CMD_NAV_LAND): frozenset({4}),  # yaw
}


def build_command_long(
    target_system: int, target_component: int, command: int, params, confirmation: int = 0, autopilot: str | None = None
):
    """COMMAND_LONG with up to 7 params; unused params are 0.

    A NaN is accepted only where `autopilot` ("px4" / "ardupilot") reads it as "unchanged"
    (NAN_MEANS_UNCHANGED); any other non-finite param raises ValueError naming it."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    if len(p) != 7:
        raise ValueError("COMMAND_LONG takes at most 7 params")
    allowed = NAN_MEANS_UNCHANGED.get((autopilot, command), frozenset())
    for i, v in enumerate(p, start=1):
        if not math.isfinite(v) and not (math.isnan(v) and i in allowed):
            raise ValueError(
                f"{command_name(command)} param{i} = {v}: an autopilot computes with it "
                f"({autopilot or 'any autopilot'}); send a finite value"
            )
    return mavlink.MAVLink_command_long_message(target_system, target_component, command, confirmation, *p)


def build_request_data_stream(target_system: int, target_component: int, stream_id: int, rate_hz: float):
    """REQUEST_DATA_STREAM (ArduPilot's legacy stream rates): start stream group `stream_id` at rate_hz."""
    rate = int(round(rate_hz))
    if not 1 <= rate <= 0xFFFF:
        raise ValueError(f"REQUEST_DATA_STREAM rate {rate_hz} Hz: must be 1-65535")
    return mavlink.MAVLink_request_data_stream_message(target_system, target_component, stream_id, rate, 1)


def build_timesync(ts1_ns: int):
    """TIMESYNC request (tc1 = 0): the peer answers with tc1 = its time and our ts1 echoed."""
    return mavlink.MAVLink_timesync_message(0, int(ts1_ns))


def parse_setpoint(msg) -> VelocitySetpoint:
    """The inverse of build_setpoint (tests and fakes use it to read what was sent)."""
    return VelocitySetpoint(msg.coordinate_frame, msg.type_mask, msg.vx, msg.vy, msg.vz, msg.yaw_rate)
