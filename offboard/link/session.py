"""The vehicle as the companion sees it: heartbeat, autopilot, mode, state, commands.

`VehicleSession.update()` is called once per control period: it sends the companion's
heartbeat when due, drains every pending message, keeps the newest vehicle heartbeat,
position and attitude, retries unacknowledged commands (0.5 s, 3 tries) and settles mode
requests, which count as done only when a HEARTBEAT or CURRENT_MODE shows the new mode (an
ACK alone is not enough: PX4 ACKs a mode it then does not enter, and ACKs twice). It also
sends a TIMESYNC request once a second and keeps the measured round trips.

Trust: the vehicle's sysid/compid come from its first HEARTBEAT; from then on only its
messages count. With a signing key, a HEARTBEAT counts only when signed (MAVLink lets
unsigned heartbeats through for radios; a spoofer could otherwise keep a dead link alive or
fake a mode), and a COMMAND_ACK only when it comes from the vehicle's sysid/compid and is
addressed to us (or to everyone). Another onboard controller heard on the link is recorded in
`other_companions`.

Blocking calls, used once before the loop starts (they keep our heartbeat going):
`wait_for_vehicle`, `listen_for_companions`, `start_streams`, `measure_round_trip`.

Times are on the injected clock (seconds; with --speedup they are simulated seconds).
"""

from __future__ import annotations

import enum
import statistics
from collections import Counter, deque
from dataclasses import dataclass, field

from offboard.link import codec
from offboard.link.codec import (
    Attitude,
    CommandAck,
    CurrentMode,
    Heartbeat,
    LocalPositionNed,
    StatusText,
    TimeSync,
    VehicleState,
    vehicle_state,
)


class LinkSetupError(RuntimeError):
    """The link to the vehicle could not be set up safely; the message says why."""


class VehicleNotFound(LinkSetupError):
    """No vehicle heartbeat arrived in time; the message says where and what was heard."""


class StreamError(LinkSetupError):
    """A telemetry stream the controller needs did not arrive; the message names it."""


class LinkConflict(LinkSetupError):
    """Another companion is on this vehicle or link."""


# --- autopilots and their custom modes ---------------------------------------------------------

# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
PX4_AUTO_MAIN = 4

# ArduPilot Copter: custom_mode is the mode number
ARDUPILOT_COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "FLIP": 14,
    "AUTOTUNE": 15,
    "POSHOLD": 16,
    "BRAKE": 17,
    "THROW": 18,
    "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20,
    "SMART_RTL": 21,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Autopilot(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"

    @classmethod
    def from_heartbeat(cls, hb: Heartbeat) -> Autopilot | None:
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

# commands that stand apart per message id (param1): one for LOCAL_POSITION_NED does not replace one for ATTITUDE
_PER_MESSAGE_COMMANDS = frozenset({codec.MAV_CMD_SET_MESSAGE_INTERVAL, codec.MAV_CMD_REQUEST_MESSAGE})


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

    by_source: Counter = field(default_factory=Counter)  # (sysid, compid, type) -> count

    def describe(self) -> str:
        if not self.by_source:
            return "nothing"
        parts = [f"{n} x {t} from {s}/{c}" for (s, c, t), n in self.by_source.most_common(6)]
        return ", ".join(parts)


class VehicleSession:
    def __init__(
        self,
        connection,
        clock,
        *,
        autopilot: Autopilot | None = None,
        target_system: int | None = None,
        command_timeout_s: float = 0.5,
        command_tries: int = 3,
        mode_confirm_s: float = 3.0,
        timesync_period_s: float = 1.0,
        log=None,
    ):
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
        self.current_mode: CurrentMode | None = None
        self.vehicle_address = None  # UDP: where the vehicle's first counted heartbeat came from
        self.other_companions: dict[tuple[int, int], str] = {}  # (sysid, compid) -> what gave it away
        self.ignored_unsigned_heartbeats = 0
        self.ignored_acks = 0
        self.rtt_samples_s: list[float] = []
        self.timesync_period_s = timesync_period_s
        self._timesync_sent: dict[int, float] = {}  # ts1 (ns) -> clock time sent
        self._next_timesync_s = None
        self._arrivals: dict[int, deque] = {}  # msg id -> receive times (vehicle's messages)
        self.prearm_ok: bool | None = None  # SYS_STATUS pre-arm checks; None until reported
        self._commands: list[CommandRequest] = []
        self._modes: list[ModeRequest] = []
        self._t_open = None

    # -- lifetime --
    def open(self) -> VehicleSession:
        self.connection.open()
        self._t_open = self.clock.now()
        return self

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> VehicleSession:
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
        if self.target_system is not None and self.timesync_period_s > 0:
            if self._next_timesync_s is None or now >= self._next_timesync_s:
                self._send_timesync(now)
                self._next_timesync_s = now + self.timesync_period_s

    def _update_and_echo(self) -> None:
        """update() for the blocking set-up calls: what the vehicle says meanwhile is logged at once."""
        self.update()
        for text in self.pop_status_texts():
            self.log(f"vehicle says: {text.text}")

    @property
    def signed_link(self) -> bool:
        return getattr(self.connection, "signing_key", None) is not None

    def _route(self, msg, t: float) -> None:
        kind = msg.get_type()
        src, comp = _source(msg)
        self.heard.by_source[(src, comp, kind)] += 1
        if (src, comp) != (getattr(self.connection, "source_system", None), self.connection.source_component):
            self._watch_for_companion(msg, kind, src, comp)
        if kind == "SYS_STATUS" and src == self.target_system:
            self._on_sys_status(msg)
        value = codec.decode(msg, t)
        if value is None:
            return
        if isinstance(value, Heartbeat):
            locked = self.heartbeat is None
            self._on_heartbeat(value, signed=bool(getattr(msg, "_signed", False)))
            if locked and self.heartbeat is not None:
                self.vehicle_address = getattr(msg, "_peer_address", None)
            return
        if self.target_system is None or value.sysid != self.target_system:
            return
        if self.target_component is not None and comp not in (self.target_component, 0):
            return  # another component of the vehicle (camera, gimbal): not the autopilot
        self._arrivals.setdefault(msg.get_msgId(), deque(maxlen=512)).append(t)
        if isinstance(value, LocalPositionNed):
            self.position = value
        elif isinstance(value, Attitude):
            self.attitude = value
        elif isinstance(value, CommandAck):
            self._on_ack(value, msg)
        elif isinstance(value, StatusText):
            self.status_texts.append(value)
        elif isinstance(value, CurrentMode):
            self.current_mode = value
            self._settle_modes(t)
        elif isinstance(value, TimeSync):
            self._on_timesync(value)

    def _watch_for_companion(self, msg, kind: str, src: int, comp: int) -> None:
        """Another onboard controller on the link: its heartbeat, or setpoints it streams (forwarded)."""
        if (src, comp) in self.other_companions:
            return
        why = None
        if kind == "HEARTBEAT" and msg.type == codec.MAV_TYPE_ONBOARD_CONTROLLER:
            why = "HEARTBEAT as an onboard controller"
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET"):
            why = f"streaming {kind}"
        if why is not None:
            self.other_companions[(src, comp)] = why
            self.log(f"warning: another companion on the link: {src}/{comp} ({why})")

    def _on_heartbeat(self, hb: Heartbeat, signed: bool = False) -> None:
        if not hb.is_vehicle:
            return
        if self.target_system is not None and hb.sysid != self.target_system:
            return
        if self.target_component is not None and hb.compid != self.target_component:
            return
        autopilot = Autopilot.from_heartbeat(hb)
        if autopilot is None or (self.expected_autopilot is not None and autopilot is not self.expected_autopilot):
            return
        if self.signed_link and not signed:
            # MAVLink passes unsigned heartbeats (radios send them); on a signed link they prove nothing
            self.ignored_unsigned_heartbeats += 1
            if self.ignored_unsigned_heartbeats == 1:
                self.log(f"warning: ignoring unsigned HEARTBEAT from {hb.sysid}/{hb.compid} on a signed link")
            return
        if self.heartbeat is None:
            self.target_system, self.target_component, self.autopilot = hb.sysid, hb.compid, autopilot
        self.heartbeat = hb
        self._settle_modes(hb.t_s)

    def _settle_modes(self, t: float) -> None:
        for req in self._modes:
            if req.pending and t > req.command.first_sent_s and self.mode == req.name:
                req.state = RequestState.DONE
                req.detail = f"{self._mode_source} shows {req.name}"

    def _on_sys_status(self, msg) -> None:
        """PX4 and ArduPilot report their pre-arm checks as the PREARM_CHECK sensor bit."""
        bit = codec.MAV_SYS_STATUS_PREARM_CHECK
        if getattr(msg, "onboard_control_sensors_present", 0) & bit:
            self.prearm_ok = bool(msg.onboard_control_sensors_health & bit)

    def _on_ack(self, ack: CommandAck, msg) -> None:
        comp = _source(msg)[1]
        to_system = getattr(msg, "target_system", 0)
        to_component = getattr(msg, "target_component", 0)
        ours = (
            comp == self.target_component
            and to_system in (0, getattr(self.connection, "source_system", to_system))
            and to_component in (0, self.connection.source_component)
        )
        if not ours:
            self.ignored_acks += 1
            return
        for req in self._commands:
            if req.pending and req.command == ack.command:
                req.result = ack.result
                if ack.result == codec.MAV_RESULT_IN_PROGRESS:
                    req.last_sent_s = ack.t_s  # keep waiting, do not resend
                    continue
                accepted = ack.result == codec.MAV_RESULT_ACCEPTED
                req.state = RequestState.DONE if accepted else RequestState.FAILED
                req.detail = codec.result_name(ack.result)
                break

    # -- TIMESYNC round trip --
    def _send_timesync(self, now: float) -> None:
        ts1 = int(now * 1e9) + len(self._timesync_sent)  # unique per request
        self._timesync_sent[ts1] = now
        if len(self._timesync_sent) > 32:  # unanswered ones: forget the oldest
            self._timesync_sent.pop(next(iter(self._timesync_sent)))
        self.connection.send(codec.build_timesync(ts1))

    def _on_timesync(self, ts: TimeSync) -> None:
        if ts.tc1_ns == 0:
            return  # the vehicle's own request, not an answer to ours
        sent = self._timesync_sent.pop(ts.ts1_ns, None)
        if sent is not None:
            self.rtt_samples_s.append(ts.t_s - sent)

    def measure_round_trip(
        self, samples: int = 7, timeout_s: float = 3.0, spacing_s: float = 0.1, poll_s: float = 0.002
    ) -> float | None:
        """Block until `samples` TIMESYNC answers (or the timeout): -> median round trip, None if unanswered."""
        start = self.clock.now()
        have = len(self.rtt_samples_s)
        next_send = start
        while len(self.rtt_samples_s) - have < samples and self.clock.now() - start < timeout_s:
            now = self.clock.now()
            if now >= next_send:
                self._send_timesync(now)
                next_send = now + spacing_s
            self._update_and_echo()
            self.clock.sleep_until(self.clock.now() + poll_s)
        got = self.rtt_samples_s[have:]
        return statistics.median(got) if got else None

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
            self._update_and_echo()
            if self.heartbeat is not None:
                break
            if self.clock.now() - start > timeout_s:
                want = f" {self.expected_autopilot.value}" if self.expected_autopilot else ""
                stats = getattr(self.connection, "stats", None)
                garbage = f"; {stats.garbage} garbage frames" if stats and stats.garbage else ""
                unsigned = (
                    f"; {self.ignored_unsigned_heartbeats} unsigned vehicle heartbeats ignored (signing key "
                    "given here: is the same key set on the vehicle?)"
                    if self.ignored_unsigned_heartbeats
                    else ""
                )
                raise VehicleNotFound(
                    f"no{want} {'signed ' if self.signed_link else ''}vehicle HEARTBEAT on {self.url} within "
                    f"{timeout_s:g} s; heard: {self.heard.describe()}{garbage}{unsigned}"
                )
            self.clock.sleep_until(self.clock.now() + poll_s)
        return self.heartbeat

    def listen_for_companions(self, duration_s: float, poll_s: float = 0.02) -> None:
        """Listen (commanding nothing) for `duration_s`; raise LinkConflict if another companion is heard.
        A companion sends its heartbeat at 1 Hz, so a little over 1 s hears any that is there."""
        end = self.clock.now() + duration_s
        while not self.other_companions and self.clock.now() < end:
            self._update_and_echo()
            self.clock.sleep_until(self.clock.now() + poll_s)
        if self.other_companions:
            who = ", ".join(f"{s}/{c} ({why})" for (s, c), why in self.other_companions.items())
            raise LinkConflict(
                f"another companion is already on vehicle {self.target_system} via {self.url}: "
                f"{who}; refusing to command it (stop the other one first)"
            )

    def start_streams(
        self,
        rates_hz: dict[int, float],
        timeout_s: float = 60.0,
        window_s: float = 1.0,
        poll_s: float = 0.005,
        progress_s: float = 5.0,
    ) -> dict[int, StreamCheck]:
        """Ask for every stream the controller needs and check that each arrives.

        SET_MESSAGE_INTERVAL first; when it is refused, unanswered or the stream still does not come
        at half the rate, REQUEST_DATA_STREAM for the message's stream group (ArduPilot's legacy
        rates, which default to 0 on a new link). Each stream's rate is measured over `window_s`
        once the request settled. Raises StreamError naming every message that did not arrive
        within `timeout_s`; a stream that arrives slower than half the rate is returned with ok=False.
        ArduPilot accepts LOCAL_POSITION_NED at once but sends it only when its EKF has an origin (20-40 s
        after boot), so a missing stream is waited for with progress every `progress_s`."""
        checks = {msg_id: StreamCheck(msg_id, hz) for msg_id, hz in rates_hz.items()}
        start = self.clock.now()
        for c in checks.values():
            c.request = self.request_message_interval(c.msg_id, c.requested_hz)
            c.how = "SET_MESSAGE_INTERVAL"
        next_progress = start + progress_s
        while True:
            self._update_and_echo()
            now = self.clock.now()
            for c in checks.values():
                if not c.done:
                    self._step_stream_check(c, now, window_s)
            if all(c.done for c in checks.values()):
                return checks
            if now >= next_progress:
                next_progress = now + progress_s
                self.log(
                    f"waiting {now - start:.0f} s of {timeout_s:g} s for telemetry: "
                    + "; ".join(c.describe() for c in checks.values() if not c.done)
                    + (
                        " (ArduPilot sends LOCAL_POSITION_NED once its EKF has an origin)"
                        if self.autopilot is Autopilot.ARDUPILOT
                        else ""
                    )
                )
            if now - start > timeout_s:
                missing = [c for c in checks.values() if not c.done]
                if all(c.measured_hz > 0 for c in missing):  # arriving, only slower than asked
                    for c in missing:
                        c.done, c.ok = True, False
                    return checks
                raise StreamError(
                    "telemetry did not arrive: "
                    + "; ".join(c.describe() for c in missing if c.measured_hz == 0)
                    + f" (within {timeout_s:g} s on {self.url})"
                )
            self.clock.sleep_until(self.clock.now() + poll_s)

    def _step_stream_check(self, c: StreamCheck, now: float, window_s: float) -> None:
        settle_s = 0.2
        if c.settled_at is None:
            if c.request.state is RequestState.DONE:
                c.settled_at = now
            elif c.request.state is RequestState.FAILED:
                c.interval_result = c.request.detail
                self._fall_back(c, now)
            return
        c.measured_hz = self.arrival_rate_hz(c.msg_id, now, window_s)
        if c.measured_hz > 0 and c.first_seen_at is None:
            c.first_seen_at = now
        if now - c.settled_at < settle_s + window_s:
            return
        if c.first_seen_at is not None and now - c.first_seen_at < window_s:
            return  # a stream that just began: measure it over a whole window
        if c.measured_hz >= 0.5 * c.requested_hz:
            c.done, c.ok = True, True
        elif c.fallback_sent_at is None:
            c.interval_result = (
                c.interval_result or f"{codec.result_name(c.request.result or 0)} but {c.measured_hz:.1f} Hz"
            )
            self._fall_back(c, now)
        elif now - c.fallback_sent_at >= 1.0 and c.measured_hz == 0:
            self._fall_back(c, now)  # REQUEST_DATA_STREAM has no ACK: repeat it while nothing comes

    def _fall_back(self, c: StreamCheck, now: float) -> None:
        group = codec.DATA_STREAM_OF_MESSAGE.get(c.msg_id)
        if group is None:
            c.settled_at = now
            return
        sysid, compid = self._target()
        self.connection.send(codec.build_request_data_stream(sysid, compid, group, c.requested_hz))
        c.fallback_sent_at = now
        c.settled_at = now
        c.how = "REQUEST_DATA_STREAM"

    def arrival_rate_hz(self, msg_id: int, now: float, window_s: float = 1.0) -> float:
        """Messages of `msg_id` from the vehicle per second over the last `window_s`."""
        times = self._arrivals.get(msg_id, ())
        return sum(1 for t in times if now - window_s < t <= now) / window_s

    # -- what is known --
    @property
    def mode(self) -> str:
        """The vehicle's mode from the newest of HEARTBEAT and CURRENT_MODE."""
        if self.heartbeat is None or self.autopilot is None:
            return "UNKNOWN"
        cm = self.current_mode
        custom = cm.custom_mode if cm is not None and cm.t_s > self.heartbeat.t_s else self.heartbeat.custom_mode
        return self.autopilot.mode_name(custom)

    @property
    def _mode_source(self) -> str:
        cm = self.current_mode
        return "CURRENT_MODE" if cm is not None and self.heartbeat and cm.t_s > self.heartbeat.t_s else "heartbeat"

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.armed)

    def heartbeat_age_s(self, now_s: float) -> float:
        return float("inf") if self.heartbeat is None else now_s - self.heartbeat.t_s

    def vehicle_state(self) -> VehicleState | None:
        if self.position is None or self.attitude is None:
            return None
        cached = self._state_cache
        if cached is not None and cached[0] is self.position and cached[1] is self.attitude:
            return cached[2]  # the loop asks more than once a period; the messages are immutable
        state = vehicle_state(self.position, self.attitude)
        self._state_cache = (self.position, self.attitude, state)
        return state

    _state_cache: tuple | None = None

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
        ap = self.autopilot.value if self.autopilot else None
        self.connection.send(codec.build_command_long(sysid, compid, req.command, req.params, confirmation, ap))

    def command(self, command: int, params, label: str | None = None) -> CommandRequest:
        """Send a COMMAND_LONG now; update() retries it and records the ACK."""
        now = self.clock.now()
        params = tuple(params)
        for old in self._commands:  # a newer request of the same command supersedes the old
            if (
                old.pending
                and old.command == command
                and (command not in _PER_MESSAGE_COMMANDS or old.params[:1] == params[:1])
            ):
                old.state, old.detail = RequestState.FAILED, "superseded"
        req = CommandRequest(command, tuple(params), label or codec.command_name(command), now, now)
        self._commands.append(req)
        self._send_command(req)
        return req

    def set_mode(self, name: str) -> ModeRequest:
        params = self.autopilot.set_mode_params(name, self.armed)
        cmd = self.command(codec.MAV_CMD_DO_SET_MODE, params, f"set mode {name}")
        req = ModeRequest(
            name, cmd, cmd.first_sent_s + self.command_timeout_s * self.command_tries + self.mode_confirm_s
        )
        self._modes.append(req)
        return req

    def arm(self) -> CommandRequest:
        return self.command(codec.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm")

    def takeoff(self, altitude_m: float) -> CommandRequest:
        # yaw (param4): PX4 keeps the heading on NaN; ArduPilot ignores it and must not see a NaN
        yaw = float("nan") if self.autopilot is Autopilot.PX4 else 0.0
        return self.command(codec.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, yaw, 0.0, 0.0, float(altitude_m)), "takeoff")

    def request_message_interval(self, msg_id: int, rate_hz: float) -> CommandRequest:
        # param3 = 0: "send to the requester's link" (ArduPilot tests it; NaN aborts its SITL)
        return self.command(
            codec.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(msg_id), 1e6 / rate_hz, 0.0),
            f"stream {codec.message_name(msg_id)} at {rate_hz:g} Hz",
        )

    def stop_message(self, msg_id: int) -> CommandRequest:
        """SET_MESSAGE_INTERVAL -1: the vehicle stops sending msg_id on the requester's link."""
        return self.command(
            codec.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), -1.0, 0.0), f"stop {codec.message_name(msg_id)}"
        )

    def send_scenario_time(self, t_s: float) -> None:
        """NAMED_VALUE_FLOAT "scn_t" = the scenario time now: a simulated vehicle starts its disturbance
        clock from it (sitl-plant --disturbance-clock scenario); a real autopilot ignores it."""
        boot_ms = int((self.clock.now() - (self._t_open or 0.0)) * 1000)
        self.connection.send(codec.build_scenario_time(t_s, boot_ms))

    def send_setpoint(self, sp) -> None:
        sysid, compid = self._target()
        boot_ms = int((self.clock.now() - (self._t_open or 0.0)) * 1000)
        self.connection.send(codec.build_setpoint(sp, sysid, compid, boot_ms))


@dataclass
class StreamCheck:
    """One stream asked for by start_streams(): how, and what arrived."""

    msg_id: int
    requested_hz: float
    how: str = ""
    request: CommandRequest | None = None
    interval_result: str = ""  # why SET_MESSAGE_INTERVAL was not enough, if it was not
    settled_at: float | None = None
    fallback_sent_at: float | None = None
    first_seen_at: float | None = None
    measured_hz: float = 0.0
    done: bool = False
    ok: bool = False

    @property
    def name(self) -> str:
        return codec.message_name(self.msg_id)

    def describe(self) -> str:
        tried = "SET_MESSAGE_INTERVAL" + (f" ({self.interval_result})" if self.interval_result else "")
        if self.fallback_sent_at is not None:
            tried += ", then REQUEST_DATA_STREAM"
        return f"{self.name} at {self.measured_hz:.1f} Hz of {self.requested_hz:g} Hz requested (tried {tried})"


def _source(msg) -> tuple[int, int]:
    """(sysid, compid) of a message; frames pymavlink does not know carry them only in their header."""
    src, comp = msg.get_srcSystem(), msg.get_srcComponent()
    data = getattr(msg, "data", None)
    if not src and isinstance(data, (bytes, bytearray)) and len(data) > 6 and data[0] == codec.MAVLINK2_MAGIC:
        src, comp = data[5], data[6]
    return src, comp
