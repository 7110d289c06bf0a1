"""MAVLink messages <-> typed values: pure functions, no sockets, no clocks.

Decoding takes pymavlink message objects (anything with get_type() and the fields) plus
the local receive time, and returns frozen dataclasses in MAVLink's own frames (NED, FRD);
`vehicle_state` turns the newest position and attitude into the model's eta/nu through
offboard.frames. Building returns pymavlink message objects ready for `mav.send`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402  (common + ArduPilot)

from offboard.frames import VelocitySetpoint, model_state_from_ned  # noqa: E402

MAV_TYPE_ONBOARD_CONTROLLER = mavlink.MAV_TYPE_ONBOARD_CONTROLLER   # 18
MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS                                 # 6
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID               # 8
MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4                       # 12
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA   # 3
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED     # 128
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
MAV_SYS_STATUS_PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK   # SYS_STATUS sensor bit: pre-arm checks

MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE                    # 176
MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF                    # 22
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND                          # 21
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511

MSG_ID_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 32
MSG_ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE                      # 30

# vehicle types that are not vehicles (their heartbeats are ignored when looking for one)
NON_VEHICLE_TYPES = frozenset({mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                               mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_CAMERA})

NAN = float("nan")


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry else str(result)


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry else str(command)


# --- decoded messages ----------------------------------------------------------------------

@dataclass(frozen=True)
class Heartbeat:
    t_s: float                 # local receive time (loop clock)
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
    yaw_rate_ned_rad_s: float   # ATTITUDE.yawspeed: body z rate, ~ heading rate when level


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


Decoded = Heartbeat | LocalPositionNed | Attitude | CommandAck | StatusText


def decode(msg, t_s: float) -> Decoded | None:
    """A pymavlink message -> typed value, or None for types the companion ignores."""
    kind = msg.get_type()
    src = msg.get_srcSystem()
    if kind == "HEARTBEAT":
        return Heartbeat(t_s, src, msg.get_srcComponent(), msg.type, msg.autopilot, msg.base_mode,
                         msg.custom_mode, msg.system_status)
    if kind == "LOCAL_POSITION_NED":
        return LocalPositionNed(t_s, src, msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
    if kind == "ATTITUDE":
        return Attitude(t_s, src, msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.yawspeed)
    if kind == "COMMAND_ACK":
        return CommandAck(t_s, src, msg.command, msg.result)
    if kind == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        return StatusText(t_s, src, msg.severity, text.rstrip("\x00"))
    return None


@dataclass(frozen=True)
class VehicleState:
    """The model's state from the newest LOCAL_POSITION_NED and ATTITUDE.

    eta = [x_east_m, y_north_m, z_up_m, psi_enu_rad], nu = [u_l, u_m, u_n, omega] (FLU)."""

    eta: np.ndarray
    nu: np.ndarray
    position_t_s: float
    attitude_t_s: float

    @property
    def t_s(self) -> float:
        """When the older of its two sources arrived: the state is no fresher than that."""
        return min(self.position_t_s, self.attitude_t_s)

    def age_s(self, now_s: float) -> float:
        return now_s - self.t_s

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.eta)) and np.all(np.isfinite(self.nu)))


def vehicle_state(position: LocalPositionNed, attitude: Attitude) -> VehicleState:
    eta, nu = model_state_from_ned(position.pos_ned_m, position.vel_ned_m_s,
                                   attitude.yaw_ned_rad, attitude.yaw_rate_ned_rad_s)
    return VehicleState(eta, nu, position.t_s, attitude.t_s)


# --- messages the companion sends ------------------------------------------------------------

def build_heartbeat():
    """The companion's own 1 Hz HEARTBEAT: an onboard controller, not an autopilot."""
    return mavlink.MAVLink_heartbeat_message(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE, 3)


def build_setpoint(sp: VelocitySetpoint, target_system: int, target_component: int, time_boot_ms: int):
    """SET_POSITION_TARGET_LOCAL_NED carrying velocity + yaw rate; refuses non-finite values."""
    if not all(math.isfinite(v) for v in sp.values):
        raise ValueError(f"refusing to build a non-finite setpoint {sp.values}")
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, sp.coordinate_frame, sp.type_mask,
        0.0, 0.0, 0.0, sp.vx_m_s, sp.vy_m_s, sp.vz_m_s, 0.0, 0.0, 0.0, 0.0, sp.yaw_rate_rad_s)


def build_command_long(target_system: int, target_component: int, command: int, params, confirmation: int = 0):
    """COMMAND_LONG with up to 7 params; unused params are NaN as real clients send them."""
    p = list(params) + [NAN] * (7 - len(params))
    if len(p) != 7:
        raise ValueError("COMMAND_LONG takes at most 7 params")
    return mavlink.MAVLink_command_long_message(target_system, target_component, command, confirmation, *p)


def parse_setpoint(msg) -> VelocitySetpoint:
    """The inverse of build_setpoint (tests and fakes use it to read what was sent)."""
    return VelocitySetpoint(msg.coordinate_frame, msg.type_mask, msg.vx, msg.vy, msg.vz, msg.yaw_rate)
