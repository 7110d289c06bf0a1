"""The vehicle as the companion sees it: heartbeat, autopilot, mode, state, commands.

`VehicleSession.update()` is called once per control period: it sends the companion's
heartbeat when due, drains every pending message and routes each to the part that keeps it,
retries unacknowledged commands, settles mode requests and sends a TIMESYNC request when due.
The session is a facade over these parts (each its own module under offboard/link/):

    autopilot.py  Autopilot (PX4 / ArduPilot) and their custom-mode tables
    peers.py      Peers: which messages are the vehicle's (the lock on its first heartbeat, signing,
                  ACK addressing) and other companions heard
    vehicle.py    VehicleView: newest heartbeat, mode, position, attitude, pre-arm, status texts
    commands.py   CommandTracker: COMMAND_LONG retries, mode requests settled by the shown mode
    streams.py    StreamSetup, StreamCheck, Arrivals: stream requests, fallbacks, measured rates
    timesync.py   RoundTrip: TIMESYNC requests and the round trips they show
    outbox.py     Outbox: what goes out, addressed to the locked vehicle
    errors.py     LinkSetupError and its kinds

The session keeps the connection and the clock and routes each message to its part; its public
attributes are those of the parts, read and written through.

Blocking calls, used once before the loop starts (they keep our heartbeat going):
`wait_for_vehicle`, `listen_for_companions`, `start_streams`, `measure_round_trip`.

Times are on the injected clock (seconds; with --speedup they are simulated seconds).
"""

from __future__ import annotations

from offboard.link import codec
from offboard.link.autopilot import ARDUPILOT_COPTER_MODES, PX4_AUTO_MAIN, PX4_MODES, Autopilot, px4_custom_mode
from offboard.link.codec import (
    Attitude,
    CommandAck,
    CurrentMode,
    EkfStatusReport,
    EstimatorStatus,
    GpsRawInt,
    Heartbeat,
    LocalPositionNed,
    StatusText,
    TimeSync,
    VehicleState,
)
from offboard.link.commands import CommandRequest, CommandTracker, ModeRequest, RequestState
from offboard.link.errors import LinkConflict, LinkSetupError, StreamError, VehicleNotFound
from offboard.link.outbox import Outbox
from offboard.link.peers import Heard, Peers, source
from offboard.link.streams import Arrivals, StreamCheck, StreamSetup
from offboard.link.timesync import RoundTrip
from offboard.link.vehicle import VehicleView

__all__ = [
    "ARDUPILOT_COPTER_MODES",
    "PX4_AUTO_MAIN",
    "PX4_MODES",
    "Autopilot",
    "CommandRequest",
    "Heard",
    "LinkConflict",
    "LinkSetupError",
    "ModeRequest",
    "RequestState",
    "StreamCheck",
    "StreamError",
    "VehicleNotFound",
    "VehicleSession",
    "px4_custom_mode",
]


class _Part:
    """A session attribute kept by one of its parts: `session.x` reads and writes `session.<part>.<name>`."""

    def __init__(self, part: str, name: str | None = None):
        self.part = part
        self.name = name

    def __set_name__(self, owner, name: str) -> None:
        self.name = self.name or name

    def __get__(self, session, owner=None):
        return self if session is None else getattr(getattr(session, self.part), self.name)

    def __set__(self, session, value) -> None:
        setattr(getattr(session, self.part), self.name, value)


class VehicleSession:
    """One vehicle on one connection, as the loop uses it; the parts it composes are mapped above."""

    # who is on the link (peers.py)
    expected_autopilot = _Part("peers")
    target_system = _Part("peers")
    target_component = _Part("peers")
    vehicle_address = _Part("peers")
    heard = _Part("peers")
    other_companions = _Part("peers")
    ignored_unsigned_heartbeats = _Part("peers")
    ignored_acks = _Part("peers")
    # what is known of the vehicle (vehicle.py)
    autopilot = _Part("vehicle")
    heartbeat = _Part("vehicle")
    current_mode = _Part("vehicle")
    position = _Part("vehicle")
    attitude = _Part("vehicle")
    status_texts = _Part("vehicle")
    prearm_ok = _Part("vehicle")
    nav = _Part("vehicle")
    # commands in flight (commands.py) and the round trip (timesync.py)
    command_timeout_s = _Part("commands", "timeout_s")
    command_tries = _Part("commands", "tries")
    mode_confirm_s = _Part("commands")
    timesync_period_s = _Part("round_trip", "period_s")
    rtt_samples_s = _Part("round_trip", "samples_s")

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
        self.log = log or (lambda text: None)
        self.peers = Peers(
            connection, expected_autopilot=autopilot, target_system=target_system, log=lambda text: self.log(text)
        )
        self.vehicle = VehicleView()
        self.outbox = Outbox(connection, clock, self.peers, self.vehicle)
        self.commands = CommandTracker(
            self.vehicle,
            self.outbox.command_long,
            timeout_s=command_timeout_s,
            tries=command_tries,
            mode_confirm_s=mode_confirm_s,
        )
        self.round_trip = RoundTrip(connection, timesync_period_s)
        self.vehicle.to_local = self.round_trip.to_local_s  # states timed by the autopilot's stamps
        self.arrivals = Arrivals()  # the vehicle's messages, for the stream rates
        self.param_values: list = []  # the vehicle's PARAM_VALUE messages, for offboard.link.params

    # -- lifetime --
    def open(self) -> VehicleSession:
        self.connection.open()
        self.outbox.opened(self.clock.now())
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

    @property
    def signed_link(self) -> bool:
        return self.peers.signed_link

    # -- the periodic step --
    def update(self) -> int:
        """-> how many messages were read."""
        now = self.clock.now()
        self.connection.tick(now)
        msgs = self.connection.poll()
        for msg in msgs:
            self._route(msg, self.clock.now())
        self.commands.service(now)
        if self.target_system is not None:
            self.round_trip.tick(now)
        return len(msgs)

    def _update_and_echo(self) -> None:
        """update() for the blocking set-up calls: what the vehicle says meanwhile is logged at once."""
        self.update()
        for text in self.pop_status_texts():
            self.log(f"vehicle says: {text.text}")

    def _route(self, msg, t: float) -> None:
        kind = msg.get_type()
        src, comp = source(msg)
        if not self.peers.address_ok(msg, src):
            return  # another address claiming to be the vehicle
        self.peers.note(msg, kind, src, comp)
        if kind == "SYS_STATUS" and src == self.target_system:
            self.vehicle.on_sys_status(msg)
        if kind == "PARAM_VALUE" and src == self.target_system:
            self.param_values.append(msg)
            return
        value = codec.decode(msg, t)
        if value is None:
            return
        if isinstance(value, Heartbeat):
            self._on_heartbeat(value, msg)
            return
        if not self.peers.from_vehicle(value.sysid, comp):
            return
        self.arrivals.record(msg.get_msgId(), t)
        if isinstance(value, LocalPositionNed):
            self.vehicle.position = value
        elif isinstance(value, Attitude):
            self.vehicle.attitude = value
        elif isinstance(value, CommandAck):
            if self.peers.ack_is_ours(msg, comp):
                self.commands.on_ack(value)
        elif isinstance(value, StatusText):
            self.vehicle.status_texts.append(value)
        elif isinstance(value, CurrentMode):
            self.vehicle.current_mode = value
            self.commands.settle_modes(t)
        elif isinstance(value, TimeSync):
            self.round_trip.on_timesync(value)
        elif isinstance(value, (EstimatorStatus, EkfStatusReport, GpsRawInt)):
            self.vehicle.nav.on(value)

    def _on_heartbeat(self, hb: Heartbeat, msg) -> None:
        if not self.peers.heartbeat_counts(hb, signed=bool(getattr(msg, "_signed", False))):
            return
        if self.vehicle.heartbeat is None:
            self.peers.lock(hb, getattr(msg, "_peer_address", None))
            self.vehicle.autopilot = Autopilot.from_heartbeat(hb)
        self.vehicle.heartbeat = hb
        self.commands.settle_modes(hb.t_s)

    # -- blocking set-up --
    def wait_for_vehicle(self, timeout_s: float, poll_s: float = 0.02) -> Heartbeat:
        """Block (sending our heartbeat) until a vehicle heartbeat arrives; raise VehicleNotFound."""
        start = self.clock.now()
        while self.heartbeat is None:
            self._update_and_echo()
            if self.heartbeat is not None:
                break
            if self.clock.now() - start > timeout_s:
                raise self.peers.not_found(timeout_s, self.url)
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
            raise self.peers.conflict(self.url)

    def start_streams(
        self,
        rates_hz: dict[int, float],
        timeout_s: float = 60.0,
        window_s: float = 1.0,
        poll_s: float = 0.005,
        progress_s: float = 5.0,
    ) -> dict[int, StreamCheck]:
        """Ask for every stream the controller needs and check that each arrives (streams.py says how).

        Each stream's rate is measured over `window_s` once its request settled. Raises StreamError
        naming every message that did not arrive within `timeout_s`; a stream that arrives slower
        than half the rate is returned with ok=False. Progress is logged every `progress_s`."""
        setup = StreamSetup(
            self.clock,
            self.arrivals,
            self.vehicle,
            step=self._update_and_echo,
            request_interval=self.request_message_interval,
            request_data_stream=self.outbox.request_data_stream,
            log=self.log,
            url=self.url,
        )
        return setup.run(rates_hz, timeout_s, window_s, poll_s, progress_s)

    def arrival_rate_hz(self, msg_id: int, now: float, window_s: float = 1.0) -> float:
        """Messages of `msg_id` from the vehicle per second over the last `window_s`."""
        return self.arrivals.rate_hz(msg_id, now, window_s)

    def measure_round_trip(
        self, samples: int = 7, timeout_s: float = 3.0, spacing_s: float = 0.1, poll_s: float = 0.002
    ) -> float | None:
        """Block until `samples` TIMESYNC answers (or the timeout): -> median round trip, None if unanswered."""
        return self.round_trip.measure(self.clock, self._update_and_echo, samples, timeout_s, spacing_s, poll_s)

    # -- what is known --
    @property
    def mode(self) -> str:
        """The vehicle's mode from the newest of HEARTBEAT and CURRENT_MODE."""
        return self.vehicle.mode

    @property
    def armed(self) -> bool:
        return self.vehicle.armed

    def heartbeat_age_s(self, now_s: float) -> float:
        return self.vehicle.heartbeat_age_s(now_s)

    def vehicle_state(self) -> VehicleState | None:
        return self.vehicle.vehicle_state()

    def pop_status_texts(self) -> list[StatusText]:
        return self.vehicle.pop_status_texts()

    # -- sending --
    def command(self, command: int, params, label: str | None = None) -> CommandRequest:
        """Send a COMMAND_LONG now; update() retries it and records the ACK."""
        return self.commands.command(command, params, label, self.clock.now())

    def set_mode(self, name: str) -> ModeRequest:
        return self.commands.set_mode(name, self.autopilot.set_mode_params(name, self.armed), self.clock.now())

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

    def request_message(self, msg_id: int) -> CommandRequest:
        """MAV_CMD_REQUEST_MESSAGE: the vehicle sends msg_id once, now (0 where unused: ArduPilot)."""
        return self.command(codec.MAV_CMD_REQUEST_MESSAGE, (float(msg_id),), f"request {codec.message_name(msg_id)}")

    def stop_message(self, msg_id: int) -> CommandRequest:
        """SET_MESSAGE_INTERVAL -1: the vehicle stops sending msg_id on the requester's link."""
        return self.command(
            codec.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), -1.0, 0.0), f"stop {codec.message_name(msg_id)}"
        )

    def send_scenario_time(self, t_s: float) -> None:
        """NAMED_VALUE_FLOAT "scn_t" = the scenario time now: a simulated vehicle starts its disturbance
        clock from it (sitl-plant --disturbance-clock scenario); a real autopilot ignores it."""
        self.outbox.scenario_time(t_s)

    def send_setpoint(self, sp) -> None:
        self.outbox.setpoint(sp)
