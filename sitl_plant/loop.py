"""The simulation loop: physics at a fixed step, the vehicle logic, and the MAVLink I/O.

One thread, woken by `select` when a datagram arrives or the next stream is due.
On every wake the physics is advanced in fixed steps h (default 1/300 s of simulation
time) up to the clock's now, with the vehicle logic producing mu before each step and
its timers (offboard loss, landing, GUID_TIMEOUT) run after each step; then the received
messages are handled and the due streams sent. The clock is injected: `WallClock(S)`
runs simulation time at S x wall time (every timer and rate is in simulation time, so
--speedup scales all of them consistently); a fake clock makes the loop testable.

Disturbance clock (--disturbance-clock): d(t) of the scenario is evaluated at
- "scenario" (default): t = the companion's scenario time, so the disturbance and the
  reference share t = 0 when tracking starts. The plant cannot see when that is, so the
  companion tells it: NAMED_VALUE_FLOAT name "scn_t", value = scenario time (s), sent when
  tracking starts and then about once a second. The first one received in a flight sets
  t0 = now - value (later ones do not move it: d must not jump); d does not act before
  it, and a new flight (after a landing disarm) waits for a new one. A real autopilot
  ignores the message (PX4 turns it into a debug topic).
- "airborne": t = seconds since the vehicle first became airborne after arming;
- "boot": t = seconds since the plant started.
It never acts on the ground.
"""

from __future__ import annotations

import csv
import json
import math
import random
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from sitl_plant import frames, px4_messages
from sitl_plant.endpoint import Link, Received, mavlink
from sitl_plant.modes import (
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
    Vehicle,
)
from sitl_plant.physics import ZERO4, PhysicsModel, Vec4
from sitl_plant.streams import RateScheduler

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
TRUTH_ID = -1  # pseudo message id of the ground-truth bundle (GCS link)
RESPONSE_PUSH_HZ = 30.0  # re-send rate of a state-dependent command into the response model
MIN_WAKE_S = 0.02  # wake at least every 20 ms of sim time (timers, even with streams off)
PREFETCH_S = 0.25  # simulation time of d(t) evaluated per vectorised call

CURRENT_MODE_ID = px4_messages.MAVLINK_MSG_ID_CURRENT_MODE
EVENT_SEQUENCE_ID = px4_messages.MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE
# The onboard-link streams of PX4 (measured on a real PX4 SIH, docs/sitl_plant.md; those the plant
# has something to say in). ArduPilot streams only HEARTBEAT until asked (SET_MESSAGE_INTERVAL,
# REQUEST_DATA_STREAM); any of these rates is then its default.
ONBOARD_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    CURRENT_MODE_ID: 0.5,
    EVENT_SEQUENCE_ID: 1.0 / 3.0,
}
PX4_ONLY = (CURRENT_MODE_ID, EVENT_SEQUENCE_ID)
# REQUEST_DATA_STREAM groups (ArduPilot's assignment of messages to MAV_DATA_STREAM ids)
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME),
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
# PX4 events (EVENT.id = namespace 1 << 24 | PX4's hash of the event name, arguments packed little-endian):
# the persona's text prefix -> (sub-id, argument bytes). The ids are PX4's own (its events metadata; the
# arming refusal 133277 was also captured from a real PX4); tests/unit/sitl_plant/test_px4_events.py holds
# them against the companion's table, which decodes them (offboard/link/px4_events.py, duplicated on purpose).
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
GCS_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    TRUTH_ID: 10.0,
}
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


class Clock(Protocol):
    def now(self) -> float: ...
    def wait(self, socks: list, timeout_sim_s: float) -> list: ...


class WallClock:
    """Simulation time = speedup x wall time since construction."""

    def __init__(self, speedup: float = 1.0):
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError("speedup must be > 0")
        self.speedup = speedup
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speedup

    def at_monotonic(self, t_mono_s: float) -> float:
        """The simulation time at an instant of time.monotonic() (a datagram's arrival)."""
        return (t_mono_s - self._t0) * self.speedup

    def wait(self, socks: list, timeout_sim_s: float) -> list:
        timeout = max(0.0, timeout_sim_s / self.speedup)
        if not socks:
            time.sleep(timeout)
            return []
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except InterruptedError:
            return []
        return ready


@dataclass
class LoopConfig:
    disturbance_clock: str = "scenario"  # scenario | airborne | boot (module docstring)
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # lat, lon, alt AMSL
    noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # pos m, vel m/s, yaw rad, yaw rate rad/s
    seed: int = 0
    truth_rate_hz: float = 30.0
    params: dict[str, float] = field(default_factory=dict)
    sysid: int = 1  # PX4: instance + 1 (as PX4's start script sets MAV_SYS_ID)


@dataclass
class Measured:
    """One noisy sample of what the vehicle reports (NED / FRD), shared by all messages."""

    t: float
    ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    vel_frd: tuple[float, float, float]
    yaw_ned: float
    yaw_rate_ned: float


class SimLoop:
    def __init__(
        self,
        plant: PhysicsModel,
        vehicle: Vehicle,
        disturbance: Callable[[float], Vec4],
        onboard_links: list[Link],
        gcs_links: list[Link],
        clock: Clock,
        config: LoopConfig | None = None,
        truth_log=None,
        disturbance_batch: Callable[[list], object] | None = None,
        truth_sink=None,
    ):
        self.plant = plant
        self.vehicle = vehicle
        self.disturbance = disturbance
        self.onboard_links = onboard_links
        self.gcs_links = gcs_links
        self.clock = clock
        self.cfg = config or LoopConfig()
        self.px4 = vehicle.px4
        self.rng = random.Random(self.cfg.seed)
        self.t_phys = 0.0
        self.mu: Vec4 = ZERO4
        self.airborne_t0: float | None = None
        self.scenario_t0: float | None = None  # t_phys at the companion's scenario t = 0
        self.faults = {k: 0 for k in FAULT_KINDS}
        self.ignored: dict[str, int] = {}
        self.received = 0
        self._announced: set[str] = set()
        self.sysid = self.cfg.sysid
        self.schedulers: dict[int, RateScheduler] = {}
        onboard = {k: v for k, v in ONBOARD_RATES_HZ.items()} if self.px4 else {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
        for link in onboard_links:
            self.schedulers[id(link)] = RateScheduler(onboard)
        for link in gcs_links:
            self.schedulers[id(link)] = RateScheduler(GCS_RATES_HZ)
        self._event_seq = 0
        self._meas: Measured | None = None
        self._stop = False
        self._truth_writer = csv.writer(truth_log) if truth_log is not None else None
        self._truth_file = truth_log
        self._truth_next = 0.0
        self._dcache: dict[float, Vec4] = {}
        self._dcache_origin: float | None = None  # the clock origin and the end (t_phys) of what
        self._dcache_until = -math.inf  # _prefetch_disturbance evaluated
        self.disturbance_batch = disturbance_batch
        if self._truth_writer is not None:
            self._truth_writer.writerow(
                [
                    "t_s",
                    "t_dist_s",
                    "x_m",
                    "y_m",
                    "z_m",
                    "psi_rad",
                    "u_l_m_s",
                    "u_m_m_s",
                    "u_n_m_s",
                    "omega_rad_s",
                    "mu_x",
                    "mu_y",
                    "mu_z",
                    "mu_yaw",
                    "d_x",
                    "d_y",
                    "d_z",
                    "d_yaw",
                    "armed",
                    "mode",
                ]
            )
        self.params = dict(self.cfg.params)
        self._truth_sink = truth_sink  # sitl_plant.telemetry.TruthPublisher or None
        self._sink_next = 0.0

    @property
    def links(self) -> list[Link]:
        return self.onboard_links + self.gcs_links

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ physics
    def _dist(self, t: float) -> Vec4:
        d = self._dcache.get(t)
        if d is None:
            d = self._dcache[t] = tuple(float(v) for v in self.disturbance(t))  # type: ignore[assignment]
        return d  # type: ignore[return-value]

    def _prefetch_disturbance(self, n_steps: int) -> None:
        """Evaluate d(.) once, vectorised, at every time the next RK4 steps will ask for.

        At least n steps and PREFETCH_S of simulation time are evaluated in one call, kept across
        wakes until the steps run past them or the disturbance clock's origin moves (one numpy call
        per ~100 steps instead of one per wake). The times are computed with the same float
        operations as advance()/rk4_step, so the lookups hit exactly; a step whose time was not
        foreseen evaluates d(t) itself (the same value: d is a function of t alone)."""
        if self.disturbance_batch is None or n_steps <= 0:
            return
        t0 = self._clock_origin()
        if t0 is None:
            return
        h = self.plant.h
        if t0 == self._dcache_origin and self.t_phys + n_steps * h < self._dcache_until:
            return
        times = []
        tp = self.t_phys
        for _ in range(max(n_steps, int(PREFETCH_S / h))):
            t = tp - t0
            times.extend((t, t + h / 2, t + h))
            tp += h
        values = self.disturbance_batch(times)
        rows = values.tolist() if hasattr(values, "tolist") else values
        self._dcache = {t: tuple(row) for t, row in zip(times, rows)}
        self._dcache_origin, self._dcache_until = t0, tp

    def _clock_origin(self) -> float | None:
        """t_phys at which the disturbance clock reads 0, or None before it started."""
        clock = self.cfg.disturbance_clock
        if clock == "boot":
            return 0.0
        return self.scenario_t0 if clock == "scenario" else self.airborne_t0

    def disturbance_time(self) -> float | None:
        """t at which d(.) is evaluated now, or None while it must not act (on the ground, clock not started)."""
        if self.plant.on_ground:
            return None
        t0 = self._clock_origin()
        return None if t0 is None else self.t_phys - t0

    def advance(self, now: float) -> None:
        h = self.plant.h
        veh = self.vehicle
        if self.t_phys + h <= now:
            self._prefetch_disturbance(int((now - self.t_phys) / h) + 1)
        while self.t_phys + h <= now:
            mu, motors = veh.mu(self.plant.eta, h, self.plant.nu)
            self.mu = mu
            if veh.armed and self.airborne_t0 is None and not self.plant.on_ground:
                self.airborne_t0 = self.t_phys
            if self.plant.response is not None and veh.from_companion and motors:
                self._command_through_response(mu, veh.setpoint)
                self.plant.step(mu, self.disturbance_time(), self._dist, motors_on=motors, t=self.t_phys)
            else:
                self._shaping = False
                self.plant.step(mu, self.disturbance_time(), self._dist, motors_on=motors)
            self.t_phys += h
            if veh.armed and self.airborne_t0 is None and not self.plant.on_ground:
                self.airborne_t0 = self.t_phys
            if not veh.armed and self.plant.on_ground:
                self.airborne_t0 = self.scenario_t0 = None
            veh.update(self.t_phys, self.plant.eta, self.plant.on_ground, self.plant.nu, self.plant.mu_effective)

    def _command_through_response(self, mu: Vec4, setpoint) -> None:
        """Send a companion's command into the autopilot response model.

        A new setpoint is pushed at once; a command that drifts with the state (LOCAL_NED
        rotated by the current yaw, a yaw or position target) is re-sent at most at
        RESPONSE_PUSH_HZ, like a companion's stream, which keeps the dead-time history short."""
        if not self._shaping:
            self._shaping = True
            self.plant.reset_response(self.plant.mu_effective)
            self._pushed = (None, None, -math.inf)
        last_sp, last_mu, last_t = self._pushed
        if setpoint is not last_sp or (mu != last_mu and self.t_phys - last_t >= 1.0 / RESPONSE_PUSH_HZ):
            self.plant.command(self.t_phys, mu)
            self._pushed = (setpoint, mu, self.t_phys)

    _shaping = False
    _pushed: tuple = (None, None, -math.inf)

    # ------------------------------------------------------------------ main loop
    def run(self, until_s: float | None = None) -> None:
        while not self._stop:
            self.step_once()
            if until_s is not None and self.clock.now() >= until_s:
                self.advance(until_s + 1e-9)  # the physics to the end too (the step began before it)
                break
            nxt = min([s.next_due() for s in self.schedulers.values()] + [self.clock.now() + MIN_WAKE_S])
            socks = [s for link in self.links for s in link.fileno_list()]
            ready = self.clock.wait(socks, nxt - self.clock.now())
            self._ready = ready

    _ready: list = []

    def step_once(self) -> None:
        now = self.clock.now()
        received = [rec for link in self.links for rec in link.receive(self._ready)]
        self._ready = []
        # Each message acts at its arrival: the physics runs up to it, then it is handled. A plant
        # woken late (a loaded host) so sees a setpoint stream as the vehicle would have, instead of
        # a gap in it as long as the delay (whose offboard-loss timer then fires, wrongly).
        when = self._arrival(now)
        for t, _, rec in sorted((when(rec), k, rec) for k, rec in enumerate(received)):
            self.advance(t)
            self.received += 1
            try:
                self.handle(rec, t)
            except Exception as exc:  # a message must never take the plant down
                self._fault("handler_error", f"{rec.msg.get_type()} {type(exc).__name__}")
        self.advance(now)
        self._announce()
        for link in self.links:
            sched = self.schedulers[id(link)]
            for msg_id in sched.due(now):
                self.send_stream(link, msg_id, now)
        if self._truth_writer is not None and now >= self._truth_next:
            self._write_truth(now)
            self._truth_next = now + 1.0 / self.cfg.truth_rate_hz
        if self._truth_sink is not None and now >= self._sink_next:
            self._truth_sink.publish(
                now,
                self.plant.eta,
                self.plant.nu,
                self.plant.last_d,
                self.disturbance_time(),
                self.vehicle.mode_name(),
                self.vehicle.armed,
            )
            self._sink_next = now + 1.0 / self.cfg.truth_rate_hz

    def _arrival(self, now: float):
        """rec -> the simulation time it arrived at: the kernel's stamp, within [physics time, now];
        now where the link does not stamp or the clock does not say (a test's clock)."""
        at = getattr(self.clock, "at_monotonic", None)
        lo = self.t_phys

        def when(rec: Received) -> float:
            if at is None or rec.arrived_mono_s is None:
                return now
            return min(now, max(lo, at(rec.arrived_mono_s)))

        return when

    def _announce(self) -> None:
        """ArduPilot: a mode or arming change is announced by a HEARTBEAT at once, events by STATUSTEXT.

        PX4 (measured): the change shows in the next 1 Hz HEARTBEAT and 0.5 Hz CURRENT_MODE only, and
        refusals/failsafes are EVENT messages (the text goes to the plant's console)."""
        veh = self.vehicle
        if veh.changed:
            veh.changed = False
            if not self.px4:
                for link in self.links:
                    link.send(self.heartbeat())
        while veh.events:
            sev, text = veh.events.pop(0)
            if self.px4:
                self.event(sev, text)
            else:
                self.statustext(sev, text)

    def event(self, severity: int, text: str) -> None:
        """A PX4 EVENT to every link (no text on the wire, as PX4: the text is printed)."""
        self._event_seq = (self._event_seq + 1) & 0xFFFF
        ms = int(self.clock.now() * 1000) & 0xFFFFFFFF
        sub_id, args = next(((i, a) for prefix, i, a in PX4_EVENTS if text.startswith(prefix)), (PX4_EVENT_OTHER, b""))
        msg = px4_messages.EventMessage(
            0,
            0,
            PX4_NAMESPACE << 24 | sub_id,
            ms,
            self._event_seq,
            PX4_EVENT_LOG_LEVELS.get(severity, 0x66),
            list(args.ljust(px4_messages.EVENT_ARGUMENTS, b"\0")),
        )
        for link in self.links:
            link.send(msg)
        print(f"sitl-plant event {self._event_seq}: {text}", flush=True)

    def statustext(self, severity: int, text: str) -> None:
        for link in self.links:
            link.send(M.MAVLink_statustext_message(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ input
    def _fault(self, kind: str, detail: str = "") -> None:
        self.faults[kind] = self.faults.get(kind, 0) + 1
        if kind not in self._announced:
            self._announced.add(kind)
            self.statustext(SEV_WARNING, f"Dropped {kind}" + (f": {detail}" if detail else ""))

    def _ignore(self, kind: str) -> None:
        self.ignored[kind] = self.ignored.get(kind, 0) + 1

    def _for_us(self, sysid: int, compid: int | None) -> bool:
        return sysid in (0, self.sysid) and (compid is None or compid in (0, COMPID))

    def handle(self, rec: Received, now: float) -> None:
        msg = rec.msg
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self._fault("bad_signature" if "signature" in reason else "bad_crc" if "CRC" in reason else "garbage")
            return
        if kind.startswith("UNKNOWN_"):
            self._fault("unknown_msg", kind)
            return
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            self._ignore("unhandled")
            return
        handler(rec, msg, now)

    def _on_HEARTBEAT(self, rec, msg, now) -> None:
        pass

    def _on_COMMAND_LONG(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self._fault("wrong_target", "COMMAND_LONG")
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(rec, msg, msg.command, p, now)

    def _on_COMMAND_INT(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self._fault("wrong_target", "COMMAND_INT")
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
            self._fault("bad_command_param", f"command {cmd}")
            self.statustext(SEV_WARNING, f"Command {cmd} denied: NaN parameter")
            self._ack(rec, msg, cmd, DENIED)
            return
        if cmd in VEHICLE_COMMANDS:
            result = self.vehicle.command(cmd, p, now)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(rec.link, p, now)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0]) if _finite(p[0]) else -1
            follow_up = self.build(msg_id, now) if msg_id >= 0 else None
            result = ACCEPTED if follow_up is not None else DENIED
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow_up, result = self.autopilot_version(), ACCEPTED
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            follow_up, result = self.home_position(now), ACCEPTED
        else:
            result = UNSUPPORTED
        self._ack(rec, msg, cmd, result)
        if self.px4 and cmd == CMD_DO_SET_MODE:
            self._ack(rec, msg, cmd, result)  # real PX4 answers DO_SET_MODE twice (measured, < 5 ms apart)
        if follow_up is not None:
            rec.link.send(follow_up, rec.addr)
        self._announce()

    def _set_interval(self, link: Link, p: tuple, now: float) -> int:
        if not (_finite(p[0]) and _finite(p[1])):
            self._fault("bad_command_param", "SET_MESSAGE_INTERVAL")
            return DENIED
        msg_id = int(p[0])
        sched = self.schedulers[id(link)]
        if msg_id not in ONBOARD_RATES_HZ or (not self.px4 and msg_id in PX4_ONLY):
            return DENIED
        if self.px4 and msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return FAILED  # measured on PX4: the heartbeat rate is not negotiable
        interval = p[1]
        if 0 < interval < 1000:  # faster than 1 kHz: refuse rather than flood
            return DENIED
        if msg_id not in sched.default_hz:
            sched.default_hz[msg_id] = ONBOARD_RATES_HZ[msg_id]
        sched.set_interval_us(msg_id, interval, now)
        return ACCEPTED

    def _on_REQUEST_DATA_STREAM(self, rec, msg, now) -> None:
        """The old stream request (ArduPilot answers it; PX4 does not implement it)."""
        if self.px4 or not self._for_us(msg.target_system, msg.target_component):
            self._ignore("request_data_stream")
            return
        sched = self.schedulers.get(id(rec.link))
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
                sched.default_hz.setdefault(msg_id, ONBOARD_RATES_HZ[msg_id])
                sched.set_rate(msg_id, hz, now)

    def _on_SET_MODE(self, rec, msg, now) -> None:
        if msg.target_system not in (0, self.sysid):
            self._fault("wrong_target", "SET_MODE")
            return
        if not (msg.base_mode & FLAG_CUSTOM):
            result = DENIED
        elif self.px4:
            cm = msg.custom_mode
            result = self.vehicle.set_mode_numbers((cm >> 16) & 0xFF, (cm >> 24) & 0xFF, now)
        else:
            result = self.vehicle.set_mode_numbers(msg.custom_mode, 0, now)
        self._ack(rec, msg, M.MAVLINK_MSG_ID_SET_MODE, result)
        self._announce()

    def _on_SET_POSITION_TARGET_LOCAL_NED(self, rec, msg, now) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self._fault("wrong_target", "SET_POSITION_TARGET")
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
            self._fault(outcome, f"frame {msg.coordinate_frame} mask {msg.type_mask}")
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
        if self.scenario_t0 is None and self.vehicle.armed:
            self.scenario_t0 = self.t_phys - value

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

    # ------------------------------------------------------------------ output
    def measured(self, now: float) -> Measured:
        if self._meas is not None and self._meas.t == now:
            return self._meas
        x, y, z, psi = self.plant.eta
        u_l, u_m, u_n, w = self.plant.nu
        np_, nv, ny, nr = self.cfg.noise
        g = self.rng.gauss
        n, e, d = frames.enu_to_ned(x, y, z)
        if np_:
            n, e, d = n + g(0, np_), e + g(0, np_), d + g(0, np_)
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
        lat0, lon0, alt = self.cfg.home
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
            return px4_messages.CurrentEventSequenceMessage(self._event_seq, 0)
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return M.MAVLink_battery_status_message(
                0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, [16200] + [65535] * 9, -1, -1, -1, 100
            )
        m = self.measured(now)
        n, e, d = m.ned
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
            return M.MAVLink_odometry_message(
                us,
                M.MAV_FRAME_LOCAL_NED,
                M.MAV_FRAME_BODY_FRD,
                n,
                e,
                d,
                list(frames.quaternion_ned_from_euler(roll, pitch, m.yaw_ned)),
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
            lat0, lon0, alt0 = self.cfg.home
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
            alt0 = self.cfg.home[2]
            return M.MAVLink_altitude_message(us, alt0 - d, alt0 - d, -d, -d, math.nan, -d)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            hdg = int(round(math.degrees(m.yaw_ned))) % 360
            return M.MAVLink_vfr_hud_message(
                math.hypot(*m.vel_ned[:2]), math.hypot(*m.vel_ned[:2]), hdg, 0, self.cfg.home[2] - d, -m.vel_ned[2]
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

    def send_stream(self, link: Link, msg_id: int, now: float) -> None:
        if msg_id == TRUTH_ID:
            for msg in self.truth_messages(now):
                link.send(msg)
            return
        msg = self.build(msg_id, now)
        if msg is not None:
            link.send(msg)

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

    def _write_truth(self, now: float) -> None:
        t_dist = self.disturbance_time()
        self._truth_writer.writerow(
            [
                f"{now:.4f}",
                "" if t_dist is None else f"{t_dist:.4f}",
                *(f"{v:.6f}" for v in self.plant.state),
                *(f"{v:.6f}" for v in self.mu),
                *(f"{v:.6f}" for v in self.plant.last_d),
                int(self.vehicle.armed),
                self.vehicle.mode_name(),
            ]
        )
        self._truth_file.flush()

    # ------------------------------------------------------------------ exit
    def summary(self) -> dict:
        return {
            "sim_time_s": round(self.t_phys, 3),
            "received": self.received,
            "faults": dict(self.faults),
            "ignored": dict(self.ignored),
            "sent": {link.name: link.sent for link in self.links},
            "state_finite": self.plant.is_finite(),
            **(
                {"signing": {link.name: link.signing_counters() for link in self.links}}
                if any(link.signing_counters() for link in self.links)
                else {}
            ),
        }

    def print_summary(self, stream=None) -> None:
        print("sitl-plant counters: " + json.dumps(self.summary()), file=stream or sys.stderr, flush=True)


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
