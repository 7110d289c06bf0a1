"""Test doubles for the flight loop: a scripted MAVLink vehicle behind a fake link.

Messages go through real MAVLink 2 packing and parsing both ways, so what the loop sends
is checked on the wire format, not just as Python objects."""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from offboard.frames import MAV_FRAME_BODY_NED, vel_body_frd_to_world_ned_m_s  # noqa: E402

PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
APM_STABILIZE, APM_GUIDED, APM_LOITER, APM_LAND = 0, 4, 5, 9


def wire(msg, src_system: int, src_component: int):
    """Pack with a MAVLink 2 encoder and parse back: the message as a receiver sees it."""
    enc = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    enc.robust_parsing = True
    buf = msg.pack(enc)
    dec = mavlink.MAVLink(None)
    out = dec.parse_buffer(buf)
    assert out and len(out) == 1, out
    return out[0]


class FakeVehicle:
    """A point-mass vehicle following velocity setpoints with a 0.15 s lag, PX4 or ArduPilot flavoured."""

    def __init__(self, clock, autopilot: str = "px4", sysid: int = 1, telemetry_hz: float = 50.0):
        self.clock = clock
        self.px4 = autopilot == "px4"
        self.sysid = sysid
        self.telemetry_hz = telemetry_hz
        self.pos_ned = np.zeros(3)
        self.vel_ned = np.zeros(3)
        self.yaw_ned = 0.0
        self.yaw_rate = 0.0
        self.armed = False
        self.custom_mode = PX4_POSCTL if self.px4 else APM_STABILIZE
        self.setpoints: list = []  # (t, message)
        self.commands: list = []  # (t, COMMAND_LONG message)
        self.heartbeats_from_companion: list = []
        self.refuse: set[int] = set()
        self.reject_next: dict[int, list] = {}  # command -> [MAV_RESULT, times]: refused that often first
        self.prearm_ok: bool | None = None  # None: no SYS_STATUS at all
        self.silent = False  # nothing at all is sent (link dead)
        self.telemetry_paused = False  # heartbeats only
        self.no_ack: set[int] = set()
        self.ignore_modes = False  # ACK mode changes but do not make them
        self._t = clock.now()
        self._next_hb = self._t
        self._next_tel = self._t
        self._outbox: list = []
        self.takeoff_alt = None
        # ArduPilot Copter: no telemetry on a new link until asked (stream rates default to 0)
        self.streams_need_request = False
        self.intervals_set: set[int] = set()  # message ids SET_MESSAGE_INTERVAL enabled
        self.data_streams: dict[int, int] = {}  # REQUEST_DATA_STREAM group -> rate
        self.aborted = False  # ArduPilot SITL: a NaN it computes with traps and aborts
        self._injected: list = []

    # -- companion -> vehicle --
    def receive(self, msg) -> None:
        m = wire(msg, 1, 191)
        t = self.clock.now()
        kind = m.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append((t, m))
        elif kind == "HEARTBEAT":
            self.heartbeats_from_companion.append((t, m))
        elif kind == "COMMAND_LONG":
            self.commands.append((t, m))
            if not self.px4 and any(math.isnan(getattr(m, f"param{i}")) for i in range(1, 8)):
                self.aborted = self.silent = True
                return
            self._command(m)
        elif kind == "REQUEST_DATA_STREAM":
            self.data_streams[m.req_stream_id] = m.req_message_rate
        elif kind == "TIMESYNC" and m.tc1 == 0:
            self._outbox.append(mavlink.MAVLink_timesync_message(int(t * 1e9) + 1, m.ts1))

    def _ack(self, command, result):
        if command not in self.no_ack:
            self._outbox.append(mavlink.MAVLink_command_ack_message(command, result, 0, 0, 1, 191))

    def _command(self, m):
        cmd = m.command
        if cmd in self.refuse:
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)
            return
        pending = self.reject_next.get(cmd)
        if pending and pending[1] > 0:
            pending[1] -= 1
            self._ack(cmd, pending[0])
            return
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 == 1
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if self.px4:
                mode = (int(m.param2) << 16) | (int(m.param3) << 24 if int(m.param2) == 4 else 0)
                if mode == PX4_OFFBOARD and not self._fresh_setpoint():
                    self._ack(cmd, mavlink.MAV_RESULT_DENIED)
                    return
            else:
                mode = int(m.param2)
            if not self.ignore_modes:
                self.custom_mode = mode
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.takeoff_alt = m.param7
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals_set.add(int(m.param1))
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)

    def _fresh_setpoint(self) -> bool:
        return bool(self.setpoints) and self.clock.now() - self.setpoints[-1][0] < 0.5

    def set_mode_externally(self, custom_mode: int) -> None:
        self.custom_mode = custom_mode

    # -- vehicle -> companion --
    def advance(self) -> list:
        t_end = self.clock.now()
        out = []
        while self._t < t_end - 1e-12:
            dt = min(0.01, t_end - self._t)
            self._integrate(dt)
            self._t += dt
            if self._t >= self._next_hb - 1e-12:
                self._next_hb += 1.0
                if not self.silent:
                    out.append(self._heartbeat())
            if self._t >= self._next_tel - 1e-12:
                self._next_tel += 1.0 / self.telemetry_hz
                if not (self.silent or self.telemetry_paused):
                    out += self._telemetry()
        if not self.silent:
            out += self._outbox
        self._outbox = []
        injected, self._injected = self._injected, []
        return [wire(m, self.sysid, 1) for m in out] + injected

    def _tracking(self) -> bool:
        return self.armed and self.custom_mode == (PX4_OFFBOARD if self.px4 else APM_GUIDED)

    def _integrate(self, dt):
        want = np.zeros(3)
        want_rate = 0.0
        if self._tracking() and self._fresh_setpoint():
            sp = self.setpoints[-1][1]
            v = np.array([sp.vx, sp.vy, sp.vz])
            want = vel_body_frd_to_world_ned_m_s(v, self.yaw_ned) if sp.coordinate_frame == MAV_FRAME_BODY_NED else v
            want_rate = sp.yaw_rate
        elif not self.px4 and self.armed and self.takeoff_alt is not None and self.custom_mode == APM_GUIDED:
            want = np.array([0.0, 0.0, -1.0 if -self.pos_ned[2] < self.takeoff_alt else 0.0])
        if self.armed and self.custom_mode == (PX4_LAND if self.px4 else APM_LAND):
            want = np.array([0.0, 0.0, 1.0])  # descend at 1 m/s, disarm on the ground
            if -self.pos_ned[2] < 0.02:
                self.armed = False
        if not self.armed:
            want = np.zeros(3)
        a = (want - self.vel_ned) / 0.15
        self.vel_ned = self.vel_ned + a * dt
        self.yaw_rate = self.yaw_rate + (want_rate - self.yaw_rate) / 0.15 * dt
        self.pos_ned = self.pos_ned + self.vel_ned * dt
        if self.pos_ned[2] > 0:  # the ground
            self.pos_ned[2] = 0.0
            self.vel_ned[2] = min(self.vel_ned[2], 0.0)
        self.yaw_ned = math.remainder(self.yaw_ned + self.yaw_rate * dt, 2 * math.pi)

    def _heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        ap = mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, mavlink.MAV_STATE_ACTIVE, 3
        )

    def _streaming(self, msg_id: int, group: int) -> bool:
        return not self.streams_need_request or msg_id in self.intervals_set or self.data_streams.get(group, 0) > 0

    def _telemetry(self):
        ms = int(self._t * 1000)
        p, v = self.pos_ned, self.vel_ned
        out = []
        if self.prearm_ok is not None:
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            out.append(
                mavlink.MAVLink_sys_status_message(
                    bit, bit, bit if self.prearm_ok else 0, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0
                )
            )
        if self._streaming(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAV_DATA_STREAM_POSITION):
            out.append(mavlink.MAVLink_local_position_ned_message(ms, p[0], p[1], p[2], v[0], v[1], v[2]))
        if self._streaming(mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAV_DATA_STREAM_EXTRA1):
            out.append(mavlink.MAVLink_attitude_message(ms, 0.0, 0.0, self.yaw_ned, 0.0, 0.0, self.yaw_rate))
        return out

    def inject(self, msg, src_system: int, src_component: int) -> None:
        """Something else on the link (another companion, a spoofer): delivered with the next poll."""
        self._injected.append(wire(msg, src_system, src_component))


class FakeLink:
    """Stands in for MavlinkConnection: same methods, talks to a FakeVehicle."""

    source_system = 1
    source_component = 191
    signing_key = None

    def __init__(self, vehicle: FakeVehicle, url: str = "fake:vehicle"):
        self.vehicle = vehicle
        self.url = url
        self.opened = False
        self.sent: list = []
        self._next_hb = None

    def open(self):
        self.opened = True
        return self

    def close(self):
        self.opened = False

    def tick(self, now_s):
        from offboard.link.codec import build_heartbeat

        if self._next_hb is None or now_s >= self._next_hb:
            self.send(build_heartbeat())
            self._next_hb = now_s + 1.0

    def poll(self):
        return self.vehicle.advance()

    def send(self, msg):
        self.sent.append(msg)
        self.vehicle.receive(msg)
