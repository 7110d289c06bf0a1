"""What the simulated vehicle says: each MAVLink message it produces, built from the state (no I/O).

`MessageBuilder.build(msg_id, now)` gives the message with that id as it stands now (a stream's
next sample or a REQUEST_MESSAGE answer). All position and velocity messages of one instant share
one noisy sample (`Measured`); the noise generator is seeded, so a run is reproducible. The truth
bundle (applied disturbance, true state) is for tools on the GCS link only. PX4 events are built
here too: PX4 reports refusals and failsafes with EVENT messages whose ids are its own.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass

from sitl_plant import frames, px4_messages
from sitl_plant.endpoint import mavlink
from sitl_plant.navigation import Navigation
from sitl_plant.physics import PhysicsModel

M = mavlink
CURRENT_MODE_ID = px4_messages.MAVLINK_MSG_ID_CURRENT_MODE
EVENT_SEQUENCE_ID = px4_messages.MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE
# SYS_STATUS sensor bits: gyro, accel, mag, abs pressure, GPS, angular rate ctl, attitude,
# yaw position, z/alt control, xy position control, motor outputs, AHRS, prearm check.
SENSORS = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152 | M.MAV_SYS_STATUS_PREARM_CHECK
PX4_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 official
ARDUPILOT_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)
# PX4 events (EVENT.id = namespace 1 << 24 | PX4's hash of the event name, arguments packed little-endian):
# the persona's text prefix -> (sub-id, argument bytes). The ids are PX4's own (its events metadata);
# tests/unit/sitl_plant/test_px4_events.py holds them against the companion's table, which decodes them
# (offboard/link/px4_events.py, duplicated on purpose).
PX4_NAMESPACE = 1
PX4_EVENTS = (
    ("Arming denied", 133277, b""),  # commander_arm_denied_resolve_failures
    ("Armed", 9489139, bytes([4])),  # commander_armed_by: external command
    ("Disarming denied", 9091509, b""),  # commander_disarm_denied_not_landed
    ("Disarmed by landing", 16017271, bytes([6])),  # commander_disarmed_by: landing
    ("Disarmed", 16017271, bytes([4])),  # commander_disarmed_by: external command
    ("Failsafe: offboard lost, returning", 14605264, bytes(4) + bytes([6])),  # failsafe_enter_generic: RTL
    ("Failsafe: offboard lost, landing", 14605264, bytes(4) + bytes([7])),  # ... Land
    ("Failsafe: offboard lost", 14605264, bytes(4) + bytes([5])),  # ... Hold
    ("Offboard denied", 3087815, b""),  # check_modes_offboard_signal
    ("Landing detected", 9844908, b""),  # commander_landing_detected
)
PX4_EVENT_OTHER = 10503063  # commander_modeswitch_not_avail: any other refusal
PX4_EVENT_LOG_LEVELS = {2: 0x62, 4: 0x64, 5: 0x65, 6: 0x66}  # internal << 4 | external, per MAV_SEVERITY


@dataclass
class Measured:
    """One noisy sample of what the vehicle reports (NED / FRD), shared by all messages."""

    t: float
    ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    vel_frd: tuple[float, float, float]
    yaw_ned: float
    yaw_rate_ned: float


class MessageBuilder:
    """The vehicle's messages from the plant's state and the vehicle's modes.

    `vehicle` is a sitl_plant.modes.Vehicle (read only); `home` the local origin (lat, lon, alt AMSL);
    `noise` the sensor noise's standard deviations (pos m, vel m/s, yaw rad, yaw rate rad/s)."""

    def __init__(
        self,
        plant: PhysicsModel,
        vehicle,
        home: tuple[float, float, float],
        noise: tuple[float, float, float, float],
        seed: int,
        sysid: int,
    ):
        self.plant = plant
        self.vehicle = vehicle
        self.home = home
        self.noise = noise
        self.rng = random.Random(seed)
        self.sysid = sysid
        self.px4 = vehicle.px4
        self.event_seq = 0  # sequence of the newest PX4 event
        self._meas: Measured | None = None
        self.nav = Navigation(self.px4)  # GPS and estimator reports; the loop installs the fault's

    def measured(self, now: float) -> Measured:
        if self._meas is not None and self._meas.t == now:
            return self._meas
        x, y, z, psi = self.plant.eta
        u_l, u_m, u_n, w = self.plant.nu
        np_, nv, ny, nr = self.noise
        g = self.rng.gauss
        n, e, d = frames.enu_to_ned(x, y, z)
        if np_:
            n, e, d = n + g(0, np_), e + g(0, np_), d + g(0, np_)
        drift_n, drift_e = self.nav.drift_ne(now)  # a dead-reckoning estimate without GPS
        n, e = n + drift_n, e + drift_e
        vx, vy, vz, yaw_rate = frames.flu_to_frd(u_l, u_m, u_n, w)
        if nv:
            vx, vy, vz = vx + g(0, nv), vy + g(0, nv), vz + g(0, nv)
        yaw = frames.yaw_enu_to_ned(psi + (g(0, ny) if ny else 0.0))
        if nr:
            yaw_rate += g(0, nr)
        vn, ve = frames.body_ned_to_local_ned(vx, vy, yaw)
        self._meas = Measured(now, (n, e, d), (vn, ve, vz), (vx, vy, vz), yaw, yaw_rate)
        return self._meas

    def heartbeat(self):
        veh = self.vehicle
        autopilot = M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, autopilot, veh.base_mode, veh.custom_mode, veh.system_status, 3
        )

    def autopilot_version(self):
        version = PX4_VERSION if self.px4 else ARDUPILOT_VERSION
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5157 + self.sysid, [0] * 18
        )

    def home_position(self, now: float):
        """Home is the spawn point; [home] lat/lon/alt is the local origin (PX4's EKF origin)."""
        lat0, lon0, alt = self.home
        n, e, _ = frames.enu_to_ned(*self.vehicle.home_xy, 0.0)
        lat, lon = frames.local_to_global(n, e, lat0, lon0)
        return M.MAVLink_home_position_message(
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            n,
            e,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(now * 1e6),
        )

    def build(self, msg_id: int, now: float):
        """The message with this id as it stands now, or None if the plant does not produce it."""
        ms = int(now * 1000) & 0xFFFFFFFF
        us = int(now * 1e6)
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position(now)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return M.MAVLink_sys_status_message(SENSORS, SENSORS, SENSORS, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_MC, self.vehicle.landed_state)
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return M.MAVLink_system_time_message(int(time.time() * 1e6), ms)
        if msg_id == M.MAVLINK_MSG_ID_TIMESYNC:  # PX4 starts a time sync itself (a request: tc1 = 0)
            return M.MAVLink_timesync_message(0, int(now * 1e9))
        if self.px4 and msg_id == CURRENT_MODE_ID:
            cm = self.vehicle.custom_mode
            return px4_messages.CurrentModeMessage(0, cm, cm)
        if self.px4 and msg_id == EVENT_SEQUENCE_ID:
            return px4_messages.CurrentEventSequenceMessage(self.event_seq, 0)
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return M.MAVLink_battery_status_message(
                0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, [16200] + [65535] * 9, -1, -1, -1, 100
            )
        if self.px4 and msg_id == M.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
            return self.nav.estimator_status(now)
        if not self.px4 and msg_id == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            return self.nav.ekf_status_report(now)
        m = self.measured(now)
        n, e, d = m.ned
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:  # the receiver: the truth, not the drifting estimate
            tn, te, td = frames.enu_to_ned(*self.plant.eta[:3])
            lat, lon = frames.local_to_global(tn, te, self.home[0], self.home[1])
            return self.nav.gps_raw_int(now, int(lat * 1e7), int(lon * 1e7), int(round((self.home[2] - td) * 1000)))
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(ms, n, e, d, *m.vel_ned)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, p, q = self._tilt()
            return M.MAVLink_attitude_message(ms, roll, pitch, m.yaw_ned, p, q, m.yaw_rate_ned)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            roll, pitch, p, q = self._tilt()
            return M.MAVLink_attitude_quaternion_message(
                ms, *frames.quaternion_ned_from_euler(roll, pitch, m.yaw_ned), p, q, m.yaw_rate_ned
            )
        if msg_id == M.MAVLINK_MSG_ID_ODOMETRY:
            nan21 = [math.nan] + [0.0] * 20
            roll, pitch, p, q = self._tilt()
            quaternion = list(frames.quaternion_ned_from_euler(roll, pitch, m.yaw_ned))
            return M.MAVLink_odometry_message(
                us,
                M.MAV_FRAME_LOCAL_NED,
                M.MAV_FRAME_BODY_FRD,
                n,
                e,
                d,
                quaternion,
                *m.vel_frd,
                p,
                q,
                m.yaw_rate_ned,
                nan21,
                nan21,
                0,
                M.MAV_ESTIMATOR_TYPE_GPS,
                100,
            )
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat0, lon0, alt0 = self.home
            lat, lon = frames.local_to_global(n, e, lat0, lon0)
            hdg = int(round(math.degrees(m.yaw_ned) * 100)) % 36000
            vn, ve, vd = (max(-32767, min(32767, int(round(v * 100)))) for v in m.vel_ned)
            return M.MAVLink_global_position_int_message(
                ms,
                int(lat * 1e7),
                int(lon * 1e7),
                int(round((alt0 - d) * 1000)),
                int(round(-d * 1000)),
                vn,
                ve,
                vd,
                hdg,
            )
        if msg_id == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            return self._position_target(ms)
        if msg_id == M.MAVLINK_MSG_ID_ALTITUDE:
            alt0 = self.home[2]
            return M.MAVLink_altitude_message(us, alt0 - d, alt0 - d, -d, -d, math.nan, -d)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            hdg = int(round(math.degrees(m.yaw_ned))) % 360
            return M.MAVLink_vfr_hud_message(
                math.hypot(*m.vel_ned[:2]), math.hypot(*m.vel_ned[:2]), hdg, 0, self.home[2] - d, -m.vel_ned[2]
            )
        return None

    def _tilt(self) -> tuple[float, float, float, float]:
        """(roll, pitch, roll rate, pitch rate) FRD: the 6-DoF plant's (`attitude_frd`), else level."""
        attitude = getattr(self.plant, "attitude_frd", None)
        if attitude is None:
            return 0.0, 0.0, 0.0, 0.0
        roll, pitch, _, p, q, _ = attitude()
        return roll, pitch, p, q

    def _position_target(self, ms: int):
        """The setpoint being followed, in LOCAL_NED (only while a companion's setpoint is in use)."""
        sp = self.vehicle.setpoint
        if sp is None or not self.vehicle.from_companion:
            return None
        yaw_ned = frames.yaw_enu_to_ned(self.plant.eta[3])
        pos = vel = (0.0, 0.0, 0.0)
        mask = 0x1C0  # accelerations ignored
        if sp.kind == "position":
            pos, mask = sp.xyz_ned, mask | 0x38
        else:
            vx, vy, vz = sp.xyz_ned
            if sp.frame == 8:
                vx, vy = frames.body_ned_to_local_ned(vx, vy, yaw_ned)
            vel, mask = (vx, vy, vz), mask | 0x7
        yaw, yaw_rate = (sp.yaw_ned, 0.0) if sp.yaw_mode == "angle" else (0.0, sp.yaw_ned)
        mask |= 2048 if sp.yaw_mode == "angle" else 1024  # ignore the yaw field not in use
        return M.MAVLink_position_target_local_ned_message(
            ms, M.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, 0.0, 0.0, 0.0, yaw, yaw_rate
        )

    def truth_messages(self, now: float) -> list:
        """The applied disturbance and the true state, for tools only (GCS link)."""
        us = int(now * 1e6)
        ms = int(now * 1000) & 0xFFFFFFFF
        d = self.plant.last_d
        x, y, z, psi = self.plant.eta
        u_l, u_m, u_n, w = self.plant.nu
        return [
            M.MAVLink_debug_vect_message(b"DIST_XYZ", us, d[0], d[1], d[2]),
            M.MAVLink_named_value_float_message(ms, b"dist_yaw", d[3]),
            M.MAVLink_debug_vect_message(b"TRUE_POS", us, x, y, z),
            M.MAVLink_named_value_float_message(ms, b"true_yaw", psi),
            M.MAVLink_debug_vect_message(b"TRUE_VEL", us, u_l, u_m, u_n),
            M.MAVLink_named_value_float_message(ms, b"true_omega", w),
        ]

    def event(self, severity: int, text: str, now: float):
        """The next PX4 EVENT for the persona's text (the text itself does not go on the wire)."""
        self.event_seq = (self.event_seq + 1) & 0xFFFF
        ms = int(now * 1000) & 0xFFFFFFFF
        sub_id, args = next(((i, a) for prefix, i, a in PX4_EVENTS if text.startswith(prefix)), (PX4_EVENT_OTHER, b""))
        return px4_messages.EventMessage(
            0,
            0,
            PX4_NAMESPACE << 24 | sub_id,
            ms,
            self.event_seq,
            PX4_EVENT_LOG_LEVELS.get(severity, 0x66),
            list(args.ljust(px4_messages.EVENT_ARGUMENTS, b"\0")),
        )
