"""The companion's setpoint stream: intake of SET_POSITION_TARGET_LOCAL_NED, and its loss (no I/O).

`decode_setpoint` checks one message's type mask and values alone (pure). `SetpointStream` is
handed the vehicle it feeds: it takes a decoded setpoint in the vehicle's current state (each
persona's frames, ArduPilot's GUIDED-only rule and its zero-velocity hold) and runs the loss
timers: PX4's offboard loss (COM_OF_LOSS_T, then the failsafe action) and ArduPilot's
GUID_TIMEOUT (a velocity target older than it stops the vehicle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_plant import frames
from sitl_plant.personas import SEV_CRITICAL, SEV_WARNING, Mode

# MAV_FRAME
FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
# POSITION_TARGET_TYPEMASK ignore bits
IGNORE_POS, IGNORE_VEL, IGNORE_ACC, IGNORE_YAW, IGNORE_YAW_RATE = 0x7, 0x38, 0x1C0, 1024, 2048
MAX_ABS_VEL_M_S = 20.0  # setpoint sanity bounds: beyond these a value is "absurd"
MAX_ABS_YAW_RATE = 10.0
MAX_ABS_POS_M = 10000.0
PX4_FRAMES = (FRAME_LOCAL_NED, FRAME_BODY_NED)
ARDUPILOT_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)


@dataclass(frozen=True)
class Setpoint:
    """A validated SET_POSITION_TARGET_LOCAL_NED, kept in MAVLink's frames."""

    kind: str  # "velocity" | "position" | "stop"
    frame: int
    xyz_ned: tuple[float, float, float]  # velocity (m/s) or position (m)
    yaw_mode: str  # "rate" | "angle" | "hold"
    yaw_ned: float  # rad/s for rate, rad for angle
    received_s: float


def decode_setpoint(
    type_mask: int, pos: tuple[float, float, float], vel: tuple[float, float, float], yaw: float, yaw_rate: float
) -> tuple[str, tuple[float, float, float], str, float] | str:
    """(kind, xyz, yaw_mode, yaw_value) of what the mask uses, or the fault kind if it is unusable."""
    use_vel = not (type_mask & IGNORE_VEL)
    use_pos = not (type_mask & IGNORE_POS)
    if use_pos:
        kind, xyz, limit = "position", pos, MAX_ABS_POS_M
    elif use_vel:
        kind, xyz, limit = "velocity", vel, MAX_ABS_VEL_M_S
    else:
        return "bad_type_mask"
    if not (type_mask & IGNORE_YAW):
        yaw_mode, yaw_value, yaw_limit = "angle", yaw, 4 * math.pi
    elif not (type_mask & IGNORE_YAW_RATE):
        yaw_mode, yaw_value, yaw_limit = "rate", yaw_rate, MAX_ABS_YAW_RATE
    else:
        yaw_mode, yaw_value, yaw_limit = "hold", 0.0, 1.0
    if not _finite(*xyz, yaw_value):
        return "nan_setpoint"
    if max(abs(v) for v in xyz) > limit or abs(yaw_value) > yaw_limit:
        return "absurd_setpoint"
    return kind, xyz, yaw_mode, yaw_value


class SetpointStream:
    """The latest companion setpoint of a vehicle (sitl_plant.modes.Vehicle), its freshness and its loss."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.setpoint: Setpoint | None = None
        self.guided_timeout_s: float | None = None  # GUID_TIMEOUT as set by PARAM_SET (else the option)

    def fresh(self, now: float, timeout: float) -> bool:
        return self.setpoint is not None and now - self.setpoint.received_s <= timeout

    def take(
        self,
        frame: int,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
        now: float,
    ) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED; returns None if taken, else the fault/ignore kind."""
        v = self.vehicle
        if frame not in (PX4_FRAMES if v.px4 else ARDUPILOT_FRAMES):
            if not v.px4 and v.mode is Mode.GUIDED and v.guided_sub == "setpoint":
                self.setpoint = Setpoint("stop", FRAME_LOCAL_NED, (0.0, 0.0, 0.0), "hold", 0.0, now)
                v.hold_here()
            return "bad_frame"
        decoded = decode_setpoint(type_mask, pos, vel, yaw, yaw_rate)
        if isinstance(decoded, str):
            return decoded
        kind, xyz, yaw_mode, yaw_value = decoded
        if not v.px4:
            if v.mode is not Mode.GUIDED:
                return "ignored_not_guided"
            if v.on_ground or not v.armed:
                return "ignored_landed"
            if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED) and kind == "position":
                x, y, z, psi_enu = v.eta
                dn, de = frames.body_ned_to_local_ned(xyz[0], xyz[1], frames.yaw_enu_to_ned(psi_enu))
                n0, e0, d0 = frames.enu_to_ned(x, y, z)
                xyz, frame = (n0 + dn, e0 + de, d0 + xyz[2]), FRAME_LOCAL_NED
            elif frame == FRAME_LOCAL_OFFSET_NED:
                frame = FRAME_LOCAL_NED if kind == "velocity" else frame
            elif frame == FRAME_BODY_OFFSET_NED:
                frame = FRAME_BODY_NED
        if kind == "position" and frame == FRAME_BODY_NED:
            return "bad_type_mask"  # PX4: body-frame positions are not supported
        if (
            not v.px4
            and kind == "velocity"
            and not any(xyz)
            and (yaw_mode == "hold" or (yaw_mode == "rate" and yaw_value == 0.0))
        ):
            # ArduPilot GUIDED integrates a velocity target into a position target: zero velocity
            # holds where the vehicle stops, against the disturbance (a hand-back hold)
            if self.setpoint is None or self.setpoint.kind != "stop" or v.guided_sub != "setpoint":
                v.hold_here()
            self.setpoint = Setpoint("stop", FRAME_LOCAL_NED, (0.0, 0.0, 0.0), "hold", 0.0, now)
            v.guided_sub = "setpoint"
            return None
        if yaw_mode == "hold":
            yaw_value = frames.yaw_enu_to_ned(v.eta[3])
            yaw_mode = "angle"
        new = Setpoint(kind, frame, tuple(float(c) for c in xyz), yaw_mode, float(yaw_value), now)
        if kind == "position" and (self.setpoint is None or self.setpoint.kind != "position"):
            v.loop.reset()
        self.setpoint = new
        if not v.px4:
            v.guided_sub = "setpoint"
        return None

    def check_loss(self, now: float) -> None:
        """After a physics step: PX4's offboard-loss failsafe, ArduPilot's GUIDED setpoint timeout."""
        v = self.vehicle
        opt = v.opt
        if v.px4 and v.armed and v.mode is Mode.OFFBOARD and not self.fresh(now, opt.offboard_timeout_s):
            action = opt.failsafe
            v.enter_mode({"land": Mode.LAND, "rtl": Mode.RTL}.get(action, Mode.LOITER))
            v.failsafe = True
            v.say(
                SEV_CRITICAL,
                "Failsafe: offboard lost, " + {"land": "landing", "rtl": "returning"}.get(action, "holding position"),
            )
        sp = self.setpoint
        if (
            not v.px4
            and v.mode is Mode.GUIDED
            and v.guided_sub == "setpoint"
            and sp is not None
            and sp.kind == "velocity"
            and now - sp.received_s > (self.guided_timeout_s or opt.guided_timeout_s)
        ):
            v.say(SEV_WARNING, "GUIDED: setpoint timeout, stopping")
            self.setpoint = None
            v.guided_sub = "hold"
            v.hold_here()


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
