"""What the simulated vehicle does with each MAVLink message it receives.

`MavlinkHandlers.handle(rec, now)` dispatches on the message type to `_on_<TYPE>`; a type without
a handler is counted as ignored. Input that a real autopilot would drop (garbage, bad CRC or
signature, unknown ids, wrong target, bad frames, masks or values) is counted per kind in `faults`
and announced once per kind by STATUSTEXT; what the vehicle refuses in its current state is
counted in `ignored`. Commands are acknowledged to the sender; a command that names a message
(REQUEST_MESSAGE, the capability and home requests) is answered with it right after the ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl_plant.endpoint import Link, Received, mavlink
from sitl_plant.messages import MessageBuilder
from sitl_plant.modes import Vehicle
from sitl_plant.outbox import ARDUPILOT_ONLY, ON_REQUEST, ONBOARD_RATES_HZ, PX4_ONLY, Outbox
from sitl_plant.personas import (
    ACCEPTED,
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    CMD_NAV_LAND,
    CMD_NAV_RTL,
    CMD_NAV_TAKEOFF,
    DENIED,
    FAILED,
    FLAG_CUSTOM,
    SEV_WARNING,
    UNSUPPORTED,
)

M = mavlink
COMPID = 1
FAULT_KINDS = (
    "garbage",
    "bad_crc",
    "unknown_msg",
    "wrong_target",
    "bad_frame",
    "bad_type_mask",
    "nan_setpoint",
    "absurd_setpoint",
    "bad_command_param",
    "handler_error",
    "bad_signature",
)
VEHICLE_COMMANDS = (CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_NAV_TAKEOFF, CMD_NAV_LAND, CMD_NAV_RTL)
SCENARIO_TIME_NAME = "scn_t"  # NAMED_VALUE_FLOAT from the companion: its scenario time (s)
MAX_SCENARIO_TIME_S = 1e6
# REQUEST_DATA_STREAM groups (ArduPilot's assignment of messages to MAV_DATA_STREAM ids)
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
}
# ArduPilot does arithmetic on these COMMAND_LONG params (0-based): a NaN there aborts SITL (floating-point
# trap); the persona refuses it with DENIED and says why. Commands with a location carry it in p5/p6/p7.
ARDUPILOT_USED_PARAMS = {
    CMD_ARM_DISARM: (0, 1),
    CMD_DO_SET_MODE: (0, 1),
    CMD_NAV_TAKEOFF: (4, 5, 6),
    CMD_NAV_LAND: (4, 5, 6),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: (0, 1, 2),
    M.MAV_CMD_REQUEST_MESSAGE: (0,),
}


class MavlinkHandlers:
    """The dispatcher: each received message acts on the vehicle, the links' streams or the params.

    `on_scenario_time(value_s)` is called with each valid scenario time the companion announces
    (the loop starts its disturbance clock on the first one of a flight)."""

    def __init__(
        self,
        vehicle: Vehicle,
        messages: MessageBuilder,
        outbox: Outbox,
        sysid: int,
        params: dict[str, float],
        on_scenario_time: Callable[[float], None],
    ):
        self.vehicle = vehicle
        self.messages = messages
        self.outbox = outbox
        self.sysid = sysid
        self.px4 = vehicle.px4
        self.params = params
        self.on_scenario_time = on_scenario_time
        self.faults = {k: 0 for k in FAULT_KINDS}
        self.ignored: dict[str, int] = {}
        self._announced: set[str] = set()  # fault kinds already announced

    # ------------------------------------------------------------------ counters
    def fault(self, kind: str, detail: str = "") -> None:
        self.faults[kind] = self.faults.get(kind, 0) + 1
        if kind not in self._announced:
            self._announced.add(kind)
            self.outbox.statustext(SEV_WARNING, f"Dropped {kind}" + (f": {detail}" if detail else ""))

    def _ignore(self, kind: str) -> None:
        self.ignored[kind] = self.ignored.get(kind, 0) + 1

    def _for_us(self, sysid: int, compid: int | None) -> bool:
        return sysid in (0, self.sysid) and (compid is None or compid in (0, COMPID))

    # ------------------------------------------------------------------ dispatch
    def handle(self, rec: Received, now: float) -> None:
        msg = rec.msg
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self.fault("bad_signature" if "signature" in reason else "bad_crc" if "CRC" in reason else "garbage")
            return
        if kind.startswith("UNKNOWN_"):
            self.fault("unknown_msg", kind)
            return
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            self._ignore("unhandled")
            return
        handler(rec, msg, now)

    def _on_HEARTBEAT(self, rec, msg, now) -> None:
        pass

    # ------------------------------------------------------------------ commands
    def _on_COMMAND_LONG(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.fault("wrong_target", "COMMAND_LONG")
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(rec, msg, msg.command, p, now)

    def _on_COMMAND_INT(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.fault("wrong_target", "COMMAND_INT")
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(rec, msg, msg.command, p, now)

    def _ack(self, rec, msg, command: int, result: int) -> None:
        rec.link.send(
            M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), rec.addr
        )

    def _command(self, rec, msg, cmd: int, p: tuple, now: float) -> None:
        follow_up = None
        if not self.px4 and not _finite(*(p[i] for i in ARDUPILOT_USED_PARAMS.get(cmd, ()))):
            self.fault("bad_command_param", f"command {cmd}")
            self.outbox.statustext(SEV_WARNING, f"Command {cmd} denied: NaN parameter")
            self._ack(rec, msg, cmd, DENIED)
            return
        if cmd in VEHICLE_COMMANDS:
            result = self.vehicle.command(cmd, p, now)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(rec.link, p, now)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0]) if _finite(p[0]) else -1
            follow_up = self.messages.build(msg_id, now) if msg_id >= 0 else None
            result = ACCEPTED if follow_up is not None else DENIED
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow_up, result = self.messages.autopilot_version(), ACCEPTED
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            follow_up, result = self.messages.home_position(now), ACCEPTED
        else:
            result = UNSUPPORTED
        self._ack(rec, msg, cmd, result)
        if self.px4 and cmd == CMD_DO_SET_MODE:
            self._ack(rec, msg, cmd, result)  # real PX4 answers DO_SET_MODE twice
        if follow_up is not None:
            rec.link.send(follow_up, rec.addr)
        self.outbox.announce()

    def _set_interval(self, link: Link, p: tuple, now: float) -> int:
        if not (_finite(p[0]) and _finite(p[1])):
            self.fault("bad_command_param", "SET_MESSAGE_INTERVAL")
            return DENIED
        msg_id = int(p[0])
        sched = self.outbox.schedulers[id(link)]
        known = msg_id in ONBOARD_RATES_HZ or msg_id in ON_REQUEST
        if not known or (not self.px4 and msg_id in PX4_ONLY) or (self.px4 and msg_id in ARDUPILOT_ONLY):
            return DENIED
        if self.px4 and msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return FAILED  # PX4: the heartbeat rate is not negotiable
        interval = p[1]
        if 0 < interval < 1000:  # faster than 1 kHz: refuse rather than flood
            return DENIED
        if msg_id not in sched.default_hz:
            sched.default_hz[msg_id] = ONBOARD_RATES_HZ.get(msg_id, 1.0)  # ON_REQUEST: 1 Hz by default
        sched.set_interval_us(msg_id, interval, now)
        return ACCEPTED

    def _on_REQUEST_DATA_STREAM(self, rec, msg, now) -> None:
        """The old stream request (ArduPilot answers it; PX4 does not implement it)."""
        if self.px4 or not self._for_us(msg.target_system, msg.target_component):
            self._ignore("request_data_stream")
            return
        sched = self.outbox.schedulers.get(id(rec.link))
        if sched is None or not _finite(msg.req_message_rate):
            return
        groups = (
            DATA_STREAMS.values()
            if msg.req_stream_id == M.MAV_DATA_STREAM_ALL
            else [DATA_STREAMS.get(msg.req_stream_id, ())]
        )
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for group in groups:
            for msg_id in group:
                sched.default_hz.setdefault(msg_id, ONBOARD_RATES_HZ.get(msg_id, 1.0))
                sched.set_rate(msg_id, hz, now)

    def _on_SET_MODE(self, rec, msg, now) -> None:
        if msg.target_system not in (0, self.sysid):
            self.fault("wrong_target", "SET_MODE")
            return
        if not (msg.base_mode & FLAG_CUSTOM):
            result = DENIED
        elif self.px4:
            cm = msg.custom_mode
            result = self.vehicle.set_mode_numbers((cm >> 16) & 0xFF, (cm >> 24) & 0xFF, now)
        else:
            result = self.vehicle.set_mode_numbers(msg.custom_mode, 0, now)
        self._ack(rec, msg, M.MAVLINK_MSG_ID_SET_MODE, result)
        self.outbox.announce()

    # ------------------------------------------------------------------ setpoints, scenario time
    def _on_SET_POSITION_TARGET_LOCAL_NED(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.fault("wrong_target", "SET_POSITION_TARGET")
            return
        outcome = self.vehicle.setpoint_message(
            msg.coordinate_frame,
            msg.type_mask,
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            msg.yaw,
            msg.yaw_rate,
            now,
        )
        if outcome is None:
            return
        if outcome in self.faults:
            self.fault(outcome, f"frame {msg.coordinate_frame} mask {msg.type_mask}")
        else:
            self._ignore(outcome)

    def _on_NAMED_VALUE_FLOAT(self, rec, msg, now) -> None:
        if msg.name != SCENARIO_TIME_NAME:
            self._ignore("unhandled")
            return
        value = msg.value
        if not (_finite(value) and 0.0 <= value < MAX_SCENARIO_TIME_S):
            self._ignore("bad_scenario_time")
            return
        self.on_scenario_time(value)

    # ------------------------------------------------------------------ services
    def _on_PING(self, rec, msg, now) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            rec.link.send(
                M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()), rec.addr
            )

    def _on_TIMESYNC(self, rec, msg, now) -> None:
        if msg.tc1 == 0:
            rec.link.send(M.MAVLink_timesync_message(int(now * 1e9), msg.ts1), rec.addr)

    def _on_PARAM_REQUEST_LIST(self, rec, msg, now) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        names = sorted(self.params)
        for i, name in enumerate(names):
            rec.link.send(self._param_value(name, i, len(names)), rec.addr)

    def _on_PARAM_REQUEST_READ(self, rec, msg, now) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        names = sorted(self.params)
        name = (
            msg.param_id if msg.param_index < 0 else (names[msg.param_index] if msg.param_index < len(names) else None)
        )
        if name in self.params:
            rec.link.send(self._param_value(name, names.index(name), len(names)), rec.addr)

    def _on_PARAM_SET(self, rec, msg, now) -> None:
        if msg.target_system not in (0, self.sysid) or msg.param_id not in self.params:
            return
        if _finite(msg.param_value):
            self.params[msg.param_id] = float(msg.param_value)
            if msg.param_id == "GUID_TIMEOUT" and msg.param_value > 0:  # honoured from the next check on
                self.vehicle.stream.guided_timeout_s = float(msg.param_value)
        names = sorted(self.params)
        rec.link.send(self._param_value(msg.param_id, names.index(msg.param_id), len(names)), rec.addr)

    def _param_value(self, name: str, index: int, count: int):
        return M.MAVLink_param_value_message(name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32, count, index)

    def _on_MISSION_REQUEST_LIST(self, rec, msg, now) -> None:
        if msg.target_system in (0, self.sysid):
            rec.link.send(
                M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type),
                rec.addr,
            )


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
