"""The vehicle as the companion sees it: heartbeat, autopilot, mode, state, commands.

`VehicleSession.update()` is called once per control period: it sends the companion's
heartbeat when due, drains every pending message, keeps the newest vehicle heartbeat,
position and attitude, retries unacknowledged commands (0.5 s, 3 tries) and settles mode
requests, which count as done only when a HEARTBEAT shows the new mode (an ACK alone is not
enough). Nothing here blocks except `wait_for_vehicle`, used once before the loop starts.

Times are on the injected clock (seconds; with --speedup they are simulated seconds).
"""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import dataclass, field

from offboard.link import codec
from offboard.link.codec import (Attitude, CommandAck, Heartbeat, LocalPositionNed, StatusText, VehicleState,
                                 vehicle_state)


class VehicleNotFound(RuntimeError):
    """No vehicle heartbeat arrived in time; the message says where and what was heard."""


# --- autopilots and their custom modes ---------------------------------------------------------

# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0),
    "AUTO.READY": (4, 1), "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5), "AUTO.LAND": (4, 6), "AUTO.FOLLOW_TARGET": (4, 8), "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
PX4_AUTO_MAIN = 4

# ArduPilot Copter: custom_mode is the mode number
ARDUPILOT_COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17,
    "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Autopilot(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"

    @classmethod
    def from_heartbeat(cls, hb: Heartbeat) -> "Autopilot | None":
        return {codec.MAV_AUTOPILOT_PX4: cls.PX4, codec.MAV_AUTOPILOT_ARDUPILOTMEGA: cls.ARDUPILOT}.get(hb.autopilot)

    @property
    def tracking_mode(self) -> str:
        """The mode in which the vehicle follows companion velocity setpoints."""
        return "OFFBOARD" if self is Autopilot.PX4 else "GUIDED"

    @property
    def hold_mode(self) -> str:
        """Where the vehicle holds without a pilot: Copter's LOITER needs RC throttle (without it,
        it descends at 2.5 m/s), so ArduPilot holds in GUIDED at zero velocity."""
        return "AUTO.LOITER" if self is Autopilot.PX4 else "GUIDED"

    @property
    def land_mode(self) -> str:
        return "AUTO.LAND" if self is Autopilot.PX4 else "LAND"

    def mode_name(self, custom_mode: int) -> str:
        if self is Autopilot.PX4:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            for name, (m, s) in PX4_MODES.items():
                if m == main and (s == sub or m != PX4_AUTO_MAIN):
                    return name
            return f"PX4({main},{sub})"
        for name, number in ARDUPILOT_COPTER_MODES.items():
            if number == custom_mode:
                return name
        return f"MODE({custom_mode})"

    def set_mode_params(self, name: str, armed: bool) -> tuple[float, float, float]:
        """DO_SET_MODE params 1-3: base-mode flags, then the autopilot's custom mode."""
        flags = codec.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (codec.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        if self is Autopilot.PX4:
            if name not in PX4_MODES:
                raise ValueError(f"unknown PX4 mode {name!r}")
            main, sub = PX4_MODES[name]
            return float(flags), float(main), float(sub)
        if name not in ARDUPILOT_COPTER_MODES:
            raise ValueError(f"unknown ArduPilot Copter mode {name!r}")
        return float(flags), float(ARDUPILOT_COPTER_MODES[name]), 0.0


# --- commands --------------------------------------------------------------------------------

class RequestState(enum.Enum):
    PENDING = "pending"
    DONE = "done"
    FAILED = "failed"


@dataclass
class CommandRequest:
    """One COMMAND_LONG in flight: retried until ACKed or out of tries."""

    command: int
    params: tuple
    label: str
    first_sent_s: float
    last_sent_s: float
    tries: int = 1
    state: RequestState = RequestState.PENDING
    result: int | None = None
    detail: str = ""

    @property
    def pending(self) -> bool:
        return self.state is RequestState.PENDING


@dataclass
class ModeRequest:
    """A mode change: DONE only when a HEARTBEAT received after the request shows the mode."""

    name: str
    command: CommandRequest
    deadline_s: float
    state: RequestState = RequestState.PENDING
    detail: str = ""

    @property
    def pending(self) -> bool:
        return self.state is RequestState.PENDING


@dataclass
class Heard:
    """What arrived on the link, for messages such as "no vehicle heartbeat; heard ..."."""

    by_source: Counter = field(default_factory=Counter)     # (sysid, compid, type) -> count

    def describe(self) -> str:
        if not self.by_source:
            return "nothing"
        parts = [f"{n} x {t} from {s}/{c}" for (s, c, t), n in self.by_source.most_common(6)]
        return ", ".join(parts)


class VehicleSession:
    def __init__(self, connection, clock, *, autopilot: Autopilot | None = None, target_system: int | None = None,
                 command_timeout_s: float = 0.5, command_tries: int = 3, mode_confirm_s: float = 3.0,
                 log=None):
        self.connection = connection
        self.clock = clock
        self.expected_autopilot = autopilot
        self.target_system = target_system
        self.target_component: int | None = None
        self.command_timeout_s = command_timeout_s
        self.command_tries = command_tries
        self.mode_confirm_s = mode_confirm_s
        self.log = log or (lambda text: None)
        self.autopilot: Autopilot | None = None
        self.heartbeat: Heartbeat | None = None
        self.position: LocalPositionNed | None = None
        self.attitude: Attitude | None = None
        self.heard = Heard()
        self.status_texts: list[StatusText] = []
        self.prearm_ok: bool | None = None     # SYS_STATUS pre-arm checks; None until reported
        self._commands: list[CommandRequest] = []
        self._modes: list[ModeRequest] = []
        self._t_open = None

    # -- lifetime --
    def open(self) -> "VehicleSession":
        self.connection.open()
        self._t_open = self.clock.now()
        return self

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> "VehicleSession":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def url(self) -> str:
        return getattr(self.connection, "url", "?")

    # -- the periodic step --
    def update(self) -> None:
        now = self.clock.now()
        self.connection.tick(now)
        for msg in self.connection.poll():
            self._route(msg, self.clock.now())
        self._service_commands(now)

    def _route(self, msg, t: float) -> None:
        kind = msg.get_type()
        self.heard.by_source[(msg.get_srcSystem(), msg.get_srcComponent(), kind)] += 1
        if kind == "SYS_STATUS" and msg.get_srcSystem() == self.target_system:
            self._on_sys_status(msg)
        value = codec.decode(msg, t)
        if value is None:
            return
        if isinstance(value, Heartbeat):
            self._on_heartbeat(value)
            return
        if self.target_system is None or value.sysid != self.target_system:
            return
        if isinstance(value, LocalPositionNed):
            self.position = value
        elif isinstance(value, Attitude):
            self.attitude = value
        elif isinstance(value, CommandAck):
            self._on_ack(value, msg)
        elif isinstance(value, StatusText):
            self.status_texts.append(value)

    def _on_heartbeat(self, hb: Heartbeat) -> None:
        if not hb.is_vehicle:
            return
        if self.target_system is not None and hb.sysid != self.target_system:
            return
        if self.target_component is not None and hb.compid != self.target_component:
            return
        autopilot = Autopilot.from_heartbeat(hb)
        if autopilot is None or (self.expected_autopilot is not None and autopilot is not self.expected_autopilot):
            return
        if self.heartbeat is None:
            self.target_system, self.target_component, self.autopilot = hb.sysid, hb.compid, autopilot
        self.heartbeat = hb
        for req in self._modes:
            if req.pending and hb.t_s > req.command.first_sent_s and self.mode == req.name:
                req.state = RequestState.DONE
                req.detail = f"heartbeat shows {req.name}"

    def _on_sys_status(self, msg) -> None:
        """PX4 and ArduPilot report their pre-arm checks as the PREARM_CHECK sensor bit."""
        bit = codec.MAV_SYS_STATUS_PREARM_CHECK
        if getattr(msg, "onboard_control_sensors_present", 0) & bit:
            self.prearm_ok = bool(msg.onboard_control_sensors_health & bit)

    def _on_ack(self, ack: CommandAck, msg) -> None:
        ours = getattr(msg, "target_component", 0) in (0, self.connection.source_component)
        if not ours:
            return
        for req in self._commands:
            if req.pending and req.command == ack.command:
                req.result = ack.result
                if ack.result == codec.MAV_RESULT_IN_PROGRESS:
                    req.last_sent_s = ack.t_s   # keep waiting, do not resend
                    continue
                accepted = ack.result == codec.MAV_RESULT_ACCEPTED
                req.state = RequestState.DONE if accepted else RequestState.FAILED
                req.detail = codec.result_name(ack.result)
                break

    def _service_commands(self, now: float) -> None:
        for req in self._commands:
            if not req.pending or now - req.last_sent_s < self.command_timeout_s:
                continue
            if req.tries >= self.command_tries:
                req.state = RequestState.FAILED
                req.detail = f"no COMMAND_ACK after {req.tries} tries"
                continue
            self._send_command(req, confirmation=req.tries)
            req.tries += 1
            req.last_sent_s = now
        for req in self._modes:
            if not req.pending:
                continue
            if req.command.state is RequestState.FAILED:
                req.state = RequestState.FAILED
                req.detail = f"{req.name} refused: {req.command.detail}"
            elif now > req.deadline_s:
                shown = self.mode if self.heartbeat else "no heartbeat"
                req.state = RequestState.FAILED
                req.detail = f"{req.name} not shown by the heartbeat within {self.mode_confirm_s:g} s (still {shown})"
        self._commands = [r for r in self._commands if r.pending or now - r.last_sent_s < 5.0]
        self._modes = [r for r in self._modes if r.pending or now < r.deadline_s + 5.0]

    # -- waiting for the vehicle --
    def wait_for_vehicle(self, timeout_s: float, poll_s: float = 0.02) -> Heartbeat:
        """Block (sending our heartbeat) until a vehicle heartbeat arrives; raise VehicleNotFound."""
        start = self.clock.now()
        while self.heartbeat is None:
            self.update()
            if self.heartbeat is not None:
                break
            if self.clock.now() - start > timeout_s:
                want = f" {self.expected_autopilot.value}" if self.expected_autopilot else ""
                stats = getattr(self.connection, "stats", None)
                garbage = f"; {stats.garbage} garbage frames" if stats and stats.garbage else ""
                raise VehicleNotFound(
                    f"no{want} vehicle HEARTBEAT on {self.url} within {timeout_s:g} s; heard: "
                    f"{self.heard.describe()}{garbage}")
            self.clock.sleep_until(self.clock.now() + poll_s)
        return self.heartbeat

    # -- what is known --
    @property
    def mode(self) -> str:
        if self.heartbeat is None or self.autopilot is None:
            return "UNKNOWN"
        return self.autopilot.mode_name(self.heartbeat.custom_mode)

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.armed)

    def heartbeat_age_s(self, now_s: float) -> float:
        return float("inf") if self.heartbeat is None else now_s - self.heartbeat.t_s

    def vehicle_state(self) -> VehicleState | None:
        if self.position is None or self.attitude is None:
            return None
        return vehicle_state(self.position, self.attitude)

    def pop_status_texts(self) -> list[StatusText]:
        out, self.status_texts = self.status_texts, []
        return out

    # -- sending --
    def _target(self) -> tuple[int, int]:
        if self.target_system is None:
            raise RuntimeError("no vehicle yet: call wait_for_vehicle() first")
        return self.target_system, self.target_component

    def _send_command(self, req: CommandRequest, confirmation: int = 0) -> None:
        sysid, compid = self._target()
        self.connection.send(codec.build_command_long(sysid, compid, req.command, req.params, confirmation))

    def command(self, command: int, params, label: str | None = None) -> CommandRequest:
        """Send a COMMAND_LONG now; update() retries it and records the ACK."""
        now = self.clock.now()
        for old in self._commands:          # a newer request of the same command supersedes the old
            if old.pending and old.command == command:
                old.state, old.detail = RequestState.FAILED, "superseded"
        req = CommandRequest(command, tuple(params), label or codec.command_name(command), now, now)
        self._commands.append(req)
        self._send_command(req)
        return req

    def set_mode(self, name: str) -> ModeRequest:
        params = self.autopilot.set_mode_params(name, self.armed)
        cmd = self.command(codec.MAV_CMD_DO_SET_MODE, params, f"set mode {name}")
        req = ModeRequest(name, cmd, cmd.first_sent_s + self.command_timeout_s * self.command_tries
                          + self.mode_confirm_s)
        self._modes.append(req)
        return req

    def arm(self) -> CommandRequest:
        return self.command(codec.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm")

    def takeoff(self, altitude_m: float) -> CommandRequest:
        nan = float("nan")
        return self.command(codec.MAV_CMD_NAV_TAKEOFF, (nan, nan, nan, nan, nan, nan, float(altitude_m)), "takeoff")

    def request_message_interval(self, msg_id: int, rate_hz: float) -> CommandRequest:
        return self.command(codec.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), 1e6 / rate_hz),
                            f"stream msg {msg_id} at {rate_hz:g} Hz")

    def send_setpoint(self, sp) -> None:
        sysid, compid = self._target()
        boot_ms = int((self.clock.now() - (self._t_open or 0.0)) * 1000)
        self.connection.send(codec.build_setpoint(sp, sysid, compid, boot_ms))
