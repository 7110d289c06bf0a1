"""The real-time flight loop: read -> estimate -> solve -> send -> publish, every period.

    FlightLoop(clock, session, stack, sink, settings, mu_max, approach,
               safety=SafetyMonitor(limits), stats=FlightStats(rate)).run() -> FlightResult

One periodic cycle drives everything, so setpoints keep streaming while commands wait
for their ACKs and heartbeats: nothing in a period blocks on I/O (the session drains the
socket without waiting, the sink drops rather than waits). The loop owns the phases; the
safety monitor (flight/safety.py) decides what may be commanded and the stats recorder
(flight/stats.py) keeps the figures. The phases:

    PX4:        PREFLIGHT -> STREAM (zero setpoints > 1 s) -> ENGAGE (OFFBOARD) -> ARM -> CLIMB -> TRACK -> HOLD
    ArduPilot:  PREFLIGHT -> ENGAGE (GUIDED) -> ARM -> TAKEOFF (NAV_TAKEOFF) -> CLIMB -> TRACK -> HOLD

Before anything is sent (only our heartbeat and the stream requests go out): a vehicle that is
armed or already in OFFBOARD/GUIDED is refused unless `takeover`, a disarmed one unless `arm`
(StopReason.NOT_ENGAGED). PREFLIGHT waits for telemetry, refuses a start too far away, below
the floor or outside the geofence, and waits while the autopilot reports its pre-arm checks
failing (SYS_STATUS); ENGAGE and ARM retry what the autopilot refuses for now (booting: EKF,
GPS) with a backoff until `ready_timeout_s`. CLIMB goes straight up to the take-off height
(at least the safe altitude), across at that height, then to the scenario's start eta0 with a
bounded P velocity law plus the momentum observer's estimate (controllers/approach.py).
Scenario time t = 0 when the start is reached. HOLD hands the vehicle back where it holds
without a pilot: PX4 AUTO.LOITER, ArduPilot GUIDED at zero velocity (its LOITER descends
without RC throttle); with land=True AUTO.LAND / LAND, then it waits for the disarm.

Safety, checked every period before anything is sent:
- telemetry older than `stale_after_s` (or non-finite): zero velocity and a warning; normal
  commanding resumes when it is fresh again; stale longer than the stale limit while heartbeats
  still arrive: hold, StopReason.SAFETY_STOP;
- no vehicle heartbeat for `heartbeat_timeout_s`: one zero setpoint and a hold request
  (best effort), then stop with StopReason.LINK_LOST;
- the vehicle leaves OFFBOARD/GUIDED or disarms after we engaged it (pilot took over, or a
  failsafe): stop commanding at once, StopReason.PILOT_TAKEOVER;
- every command is clamped to +-mu_max, its descent limited so the height stays above the
  floor, a non-finite one replaced by zero before it reaches the codec (which refuses
  non-finite values as a last line); a command that would leave the geofence: hold, SAFETY_STOP;
- an exception anywhere in a period: logged with its traceback, zero velocity and a hold
  request in the same period, then only the minimal hold cycle runs (StopReason.INTERNAL_ERROR);
  trace, telemetry and log failures (full disk, closed pipe) are warned about and flown through;
- request_stop() (SIGINT/SIGTERM): zero velocity, hold, StopReason.INTERRUPTED.

Times are on the injected clock (simulated seconds under --speedup); loop_ms and the other
*_ms work times are wall-clock milliseconds. telemetry_age_ms is, for each setpoint sent, the
time from the arrival of the older of the position/attitude messages it was computed from
to the moment it left (loop clock): silence on the link plus the period's own work.
"""

from __future__ import annotations

import enum
import math
import time
import traceback
from dataclasses import dataclass, field, replace

import numpy as np

from offboard.controllers.approach import ApproachLaw
from offboard.controllers.stack import ControlStack
from offboard.experiment.trace import Trace
from offboard.flight.handback import HandBack
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.flight.sample import step_sample
from offboard.flight.stats import FlightStats
from offboard.frames import setpoint_body_ned_from_mu, setpoint_local_ned_from_mu, wrap_pi
from offboard.link import codec
from offboard.link.session import Autopilot, RequestState, VehicleSession
from offboard.telemetry.sink import NullSink, StepSample

PREARM_GRACE_S = 15.0  # wait this long for SYS_STATUS pre-arm health before letting the autopilot judge


class Phase(enum.Enum):
    PREFLIGHT = "preflight"
    STREAM = "stream"
    ENGAGE = "engage"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    TRACK = "track"
    HOLD = "hold"
    DONE = "done"


class StopReason(enum.Enum):
    """Why a flight ended; the value is the process exit status."""

    COMPLETED = 0
    LINK_LOST = 3
    PILOT_TAKEOVER = 4
    REFUSED = 5  # the vehicle refused or never confirmed a step of the sequence
    NOT_ENGAGED = 6  # the companion refused to start (arming/takeover not allowed, start checks): untouched
    SAFETY_STOP = 7  # geofence or stale-telemetry limit: stopped and handed back in a hold
    INTERNAL_ERROR = 8  # an exception in the loop: logged, the vehicle told to hold
    INTERRUPTED = 130

    @property
    def exit_code(self) -> int:
        return self.value


# the autopilot refuses for now (booting, pre-arm checks) or did not answer: worth another try
RETRYABLE_RESULTS = (None, 1, 4)  # no ACK, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_FAILED


@dataclass(frozen=True)
class LoopSettings:
    rate_hz: float = 30.0
    duration_s: float = 60.0  # scenario seconds to fly
    start_eta: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0)  # eta0 [x_m, y_m, z_m, psi_rad] (ENU)
    takeoff_alt_m: float = 2.5  # straight up to this height first, then across
    stale_after_s: float = 0.3
    heartbeat_timeout_s: float = 3.0
    stream_before_engage_s: float = 1.2  # PX4 wants > 1 s of setpoints before OFFBOARD
    arm_confirm_s: float = 3.0  # heartbeat must show armed this long after the ACK
    start_tolerance_m: float = 0.25
    start_tolerance_rad: float = 0.15
    start_speed_m_s: float = 0.3
    start_dwell_s: float = 0.3
    start_timeout_s: float = 45.0  # climb + fly to start; then start anyway if within 1 m
    takeoff_timeout_s: float = 30.0
    land: bool = False
    land_timeout_s: float = 60.0  # with land: the heartbeat must show disarmed by then
    hold_settle_s: float = 0.5  # zero velocity streamed once the hold mode shows
    arm: bool = False  # the companion may arm the vehicle (--arm)
    takeover: bool = False  # ... and engage one already armed / in OFFBOARD/GUIDED
    ready_timeout_s: float = 90.0  # wait this long for the vehicle to become ready to arm
    stream_rate_hz: float = 50.0  # requested LOCAL_POSITION_NED / ATTITUDE rate
    quiet_streams: tuple[int, ...] = ()  # message ids the vehicle is asked to stop on our link
    vehicle_id: str = "1"
    trace_spool: str | None = None  # stream the flight's rows to this CSV (long flights)
    telemetry_latency_s: float = 0.0  # one way, vehicle -> us (half the measured round trip)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class _SentStep:
    """A TRACK row when the controller was not asked (stale telemetry): what was sent."""

    mu: np.ndarray
    mu_nmpc: np.ndarray
    mu_adaptive: np.ndarray
    d_hat_observer: np.ndarray
    d_hat_adaptive: np.ndarray
    eta_ref: np.ndarray
    solve_ms: float = 0.0
    iterations: int = 0
    ok: bool = True
    fallback: str = "stale_telemetry"


@dataclass
class FlightResult:
    reason: StopReason
    message: str
    trace: Trace
    timing: dict = field(default_factory=dict)
    events: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return self.reason.exit_code


class FlightLoop:
    MAX_FAULTS = 5  # exceptions in the minimal hold cycle before the loop gives up

    def __init__(
        self,
        clock,
        session: VehicleSession,
        stack: ControlStack,
        sink,
        settings: LoopSettings,
        mu_max,
        approach: ApproachLaw,
        log=None,
        perf=time.perf_counter,
        safety: SafetyMonitor | None = None,
        stats: FlightStats | None = None,
    ):
        self.clock = clock
        self.session = session
        self.stack = stack
        self.sink = sink
        self.s = settings
        self.mu_max = np.asarray(mu_max, float)
        self.approach = approach
        self._damping_z = float(approach.xi[15])  # xi16: vertical damping of eq. (4)
        self.safety = safety or SafetyMonitor(SafetyLimits())
        self.stats = stats or FlightStats(settings.rate_hz, float(getattr(clock, "speedup", 1.0)))
        self._log_fn = log or (lambda text: None)
        self.perf = perf
        self.controller = stack.kind.value
        self.trace = Trace(self.controller, settings.period_s, spool=settings.trace_spool)
        self.events: list[str] = []
        self.phase = Phase.PREFLIGHT
        self._phase_t0 = 0.0
        self._reason: StopReason | None = None
        self._message = ""
        self._stop_requested = False
        self._engaged = False  # heartbeat confirmed the tracking mode
        self._armed_seen = False
        self._touched = False  # a setpoint or a command that changes the vehicle went out
        self._request = None  # the pending command or mode request of this phase
        self._retry_at = None  # ENGAGE/ARM: when to ask again after a temporary refusal
        self._backoff_s = 1.0
        self._t_ready0 = 0.0
        self._t_start = None  # clock time of scenario t = 0
        self._last_mu = np.zeros(4)
        self._stale_since = None
        self._nonfinite_warned = False
        self._climb_origin = None
        self._over_start = False
        self._last_step = None
        self._takeoff_alt_reached = False
        self._at_start_since = None
        self.handback = HandBack(
            session, clock, settings.land, settings.hold_settle_s, settings.land_timeout_s, log=self._log
        )
        self._faults = 0
        self._degraded = False  # after an exception: only the minimal hold cycle runs
        self._sink_ok = not isinstance(sink, NullSink)  # telemetry off: no sample is built either
        self._spool_warned = False
        self._next_progress_s = 0.0
        self._seq = 0
        self._sent_age_s = math.inf

    # -- public --
    def request_stop(self) -> None:
        """Ask for an orderly stop (signal handlers call this): zero velocity, hold, exit."""
        self._stop_requested = True

    def run(self) -> FlightResult:
        s = self.s
        ses = self.session
        autopilot = ses.autopilot
        if autopilot is None:
            raise RuntimeError("session has no vehicle: wait_for_vehicle() first")
        self._log(
            f"vehicle {ses.target_system}/{ses.target_component}: {autopilot.value}, "
            f"mode {ses.mode}, {'armed' if ses.armed else 'disarmed'}"
        )
        refusal = self.safety.engage_refusal(ses.armed, ses.mode, autopilot.tracking_mode, s.arm, s.takeover)
        if refusal is not None:
            self._stop(StopReason.NOT_ENGAGED, "refused to start: " + refusal, hold=False)
            return self._result()
        if ses.armed or ses.mode == autopilot.tracking_mode:
            self._log(f"--takeover: engaging a vehicle {'armed' if ses.armed else 'disarmed'} in {ses.mode}")
        for msg_id in (codec.MSG_ID_LOCAL_POSITION_NED, codec.MSG_ID_ATTITUDE):
            ses.request_message_interval(msg_id, s.stream_rate_hz)
        for msg_id in s.quiet_streams:
            ses.stop_message(msg_id)
        self._t_ready0 = self.clock.now()
        self._enter(Phase.PREFLIGHT)
        period = s.period_s
        deadline = self.clock.now()
        while self.phase is not Phase.DONE:
            w0 = self.perf()
            self._sent_age_s = math.inf
            in_track = self.phase is Phase.TRACK
            try:
                if self._degraded:
                    _age, send_ms, compute_ms, stale = self._minimal_cycle()
                else:
                    _age, send_ms, compute_ms, stale = self._cycle(w0)
            except Exception as exc:  # noqa: BLE001 - any fault must end in a hold, never a frozen setpoint
                self._on_exception(exc)
                _age, send_ms, compute_ms, stale = math.inf, 0.0, None, True
            work_ms = (self.perf() - w0) * 1e3
            deadline += period
            now = self.clock.now()
            missed = now > deadline
            self.stats.record(in_track, missed, work_ms, send_ms, compute_ms, stale, self._sent_age_s)
            if missed:
                deadline = now  # run the next period at once, re-anchored
            else:
                self.clock.sleep_until(deadline)
        return self._result()

    def _result(self) -> FlightResult:
        self.trace.close()  # its writer thread is done: a spool failure it met is known now
        self._check_spool()
        return FlightResult(self._reason or StopReason.COMPLETED, self._message, self.trace, self.timing(), self.events)

    def timing(self) -> dict:
        return self.stats.timing()

    # -- one period --
    def _cycle(self, w0: float):
        """-> (telemetry age s, send ms, compute ms or None, stale?)"""
        s = self.s
        self.session.update()
        now = self.clock.now()
        for text in self.session.pop_status_texts():
            self._log(f"vehicle says: {text.text}")
        state = self.session.vehicle_state()
        age = state.age_s(now) if state is not None else math.inf
        fresh = state is not None and age <= s.stale_after_s and state.finite
        self._watch_staleness(fresh, age, now)

        if self.session.heartbeat_age_s(now) > s.heartbeat_timeout_s:
            self._link_lost(now)
            return age, 0.0, None, not fresh
        if self._check_takeover():
            return age, 0.0, None, not fresh
        if self._stop_requested and self.phase not in (Phase.HOLD, Phase.DONE):
            self._log("stop requested: zero velocity, then hold")
            self._stop(StopReason.INTERRUPTED, "interrupted by signal", hold=True)
            if self.phase is Phase.DONE:
                return age, 0.0, None, not fresh

        handler = getattr(self, f"_phase_{self.phase.value}")
        send_ms, compute_ms = handler(now, state, fresh)
        self._publish(now, state, age, w0)
        return age, send_ms, compute_ms, not fresh

    def _minimal_cycle(self):
        """After an exception: read, zero velocity, settle the hold request; nothing else runs."""
        self.session.update()
        now = self.clock.now()
        state = self.session.vehicle_state()
        if self.session.heartbeat_age_s(now) > self.s.heartbeat_timeout_s:
            self._log("error: vehicle heartbeat lost while holding after the error")
            self._enter(Phase.DONE)
            return math.inf, 0.0, None, True
        ms = self._send(np.zeros(4), state) if not self.s.land else 0.0
        self._settle_hold(now)
        return math.inf, ms, None, True

    def _on_exception(self, exc: BaseException) -> None:
        self._faults += 1
        where = self.phase.value
        if self._reason is None or self._faults == 1:
            self._reason = StopReason.INTERNAL_ERROR
            self._message = (
                f"internal error in the {where} phase: {type(exc).__name__}: {exc}; the vehicle was told to hold"
            )
        self._log(f"error: {type(exc).__name__} in the {where} phase: {exc}")
        for line in traceback.format_exc().rstrip().splitlines():
            self._log("  " + line)
        if self._faults > self.MAX_FAULTS or self.phase is Phase.DONE:
            self._log("error: giving up after repeated faults; the vehicle is left to its own failsafe")
            self._enter(Phase.DONE)
            return
        if self._degraded:
            return  # the hold request is already out; keep settling it
        self._degraded = True
        try:
            if not (self._touched and self.session.armed):
                self._log("the vehicle was not engaged: nothing to hold")
                self._enter(Phase.DONE)
                return
            self._send(np.zeros(4), self.session.vehicle_state())
            self._request_hold()
        except Exception as again:  # noqa: BLE001 - the hold request itself failed
            self._faults += 1
            self.phase = Phase.HOLD
            self.handback.retry_at(self.clock.now() + 0.5)
            self._log(
                f"error: could not request the hold ({type(again).__name__}: {again}); "
                "streaming zero velocity while retrying"
            )

    def _phase_preflight(self, now, state, fresh):
        """Nothing moves: telemetry, the start checks, and the autopilot's own readiness."""
        s = self.s
        waited = now - self._t_ready0
        if waited > s.ready_timeout_s:
            what = (
                "no fresh LOCAL_POSITION_NED + ATTITUDE"
                if not fresh
                else "the autopilot still reports its pre-arm checks failing"
            )
            self._stop(StopReason.REFUSED, f"vehicle not ready within {s.ready_timeout_s:g} s: {what}", hold=False)
            return 0.0, None
        if not fresh:
            self._progress(now, f"waiting for telemetry ({waited:.0f} s of {s.ready_timeout_s:g} s)")
            return 0.0, None
        refusal = self.safety.start_refusal(state.eta, s.start_eta)
        if refusal is not None:
            self._stop(StopReason.NOT_ENGAGED, "refused to start: " + refusal, hold=False)
            return 0.0, None
        prearm = getattr(self.session, "prearm_ok", None)
        if prearm is False and not self.session.armed:
            if waited < PREARM_GRACE_S:
                self._progress(
                    now,
                    f"waiting for the vehicle's pre-arm checks ({waited:.0f} s of "
                    f"{PREARM_GRACE_S:g} s, then arming is tried: the autopilot decides)",
                )
                return 0.0, None
            # ArduCopter can keep the SYS_STATUS pre-arm bit unhealthy in a mode it is not armed in
            # (measured: STABILIZE on SITL for > 90 s) while GUIDED arms at once. The autopilot runs
            # its own checks on the arm command, and ENGAGE/ARM retry its refusals until ready_timeout_s.
            self._log(
                f"pre-arm checks still reported failing after {waited:.0f} s: asking the autopilot "
                "(it refuses an arm that is not safe; refusals are retried)"
            )
        if waited > 1.0:
            self._log(f"vehicle ready after {waited:.1f} s")
        self._enter(Phase.STREAM if self.session.autopilot is Autopilot.PX4 else Phase.ENGAGE)
        return 0.0, None

    def _phase_stream(self, now, state, fresh):
        ms = self._send(np.zeros(4), state)
        if now - self._phase_t0 >= self.s.stream_before_engage_s:
            self._enter(Phase.ENGAGE)
        return ms, None

    def _phase_engage(self, now, state, fresh):
        ap = self.session.autopilot
        ms = self._send(np.zeros(4), state) if ap is Autopilot.PX4 else 0.0
        if self._request is None:
            if self.session.mode == ap.tracking_mode:
                self._engaged_now()
                return ms, None
            if self._retry_at is None or now >= self._retry_at:
                self._touched = True
                self._request = self.session.set_mode(ap.tracking_mode)
        elif self._request.state is RequestState.DONE:
            self._engaged_now()
        elif self._request.state is RequestState.FAILED:
            self._retry_or_stop(now, f"{ap.tracking_mode}", self._request.command.result, self._request.detail)
        return ms, None

    def _retry_or_stop(self, now, what: str, result, detail: str) -> None:
        """A temporary refusal while the autopilot boots (EKF, GPS, pre-arm checks): ask again
        with a growing pause until the ready timeout; anything else ends the flight."""
        left = self._t_ready0 + self.s.ready_timeout_s - now
        if result in RETRYABLE_RESULTS and left > self._backoff_s:
            self._log(
                f"vehicle refused {what} for now ({detail}); retrying in {self._backoff_s:.0f} s "
                f"({now - self._t_ready0:.0f} s of {self.s.ready_timeout_s:g} s)"
            )
            self._retry_at = now + self._backoff_s
            self._backoff_s = min(2 * self._backoff_s, 5.0)
            self._request = None
            return
        self._stop(StopReason.REFUSED, f"vehicle refused {what}: {detail}", hold=False)

    def _engaged_now(self):
        self._engaged = True
        self._log(f"vehicle in {self.session.mode}")
        if self.session.armed:
            self._armed_seen = True
            self._enter(Phase.CLIMB)
        else:
            self._enter(Phase.ARM)

    def _phase_arm(self, now, state, fresh):
        ap = self.session.autopilot
        ms = self._send(np.zeros(4), state) if ap is Autopilot.PX4 else 0.0
        if self._request is None and not self.session.armed:
            if self._retry_at is not None and now < self._retry_at:
                return ms, None
            self._touched = True
            self._request = self.session.arm()
        if self.session.armed:
            self._armed_seen = True
            self._log("armed")
            if ap is Autopilot.ARDUPILOT:
                self._enter(Phase.TAKEOFF)
                self._request = self.session.takeoff(self.s.takeoff_alt_m)
                self._log(f"takeoff to {self.s.takeoff_alt_m:g} m")
            else:
                self._enter(Phase.CLIMB)
        elif self._request.state is RequestState.FAILED:
            self._retry_or_stop(now, "to arm", self._request.result, self._request.detail)
        elif self._request.state is RequestState.DONE and now - self._request.last_sent_s > self.s.arm_confirm_s:
            self._stop(StopReason.REFUSED, "arm was acknowledged but the heartbeat never showed armed", hold=False)
        return ms, None

    def _phase_takeoff(self, now, state, fresh):
        # ArduPilot: velocity setpoints would cancel the takeoff, so none are sent here
        if self._request.state is RequestState.FAILED:
            self._stop(StopReason.REFUSED, f"vehicle refused NAV_TAKEOFF: {self._request.detail}", hold=True)
        elif fresh and state.eta[2] >= self.s.takeoff_alt_m - max(0.15, 0.1 * self.s.takeoff_alt_m):
            self._takeoff_alt_reached = True
            self._enter(Phase.CLIMB)
        elif now - self._phase_t0 > self.s.takeoff_timeout_s:
            self._stop(
                StopReason.REFUSED,
                f"takeoff did not reach {self.s.takeoff_alt_m:g} m within {self.s.takeoff_timeout_s:g} s",
                hold=True,
            )
        return 0.0, None

    def _climb_target(self, eta) -> np.ndarray:
        """Straight up to the take-off height, across at max(take-off height, start height), then
        to the start: a low start is reached from above, the descent limited by the floor."""
        s = self.s
        start = np.asarray(s.start_eta, float)
        if not self._takeoff_alt_reached:
            o = self._climb_origin
            return np.array([o[0], o[1], s.takeoff_alt_m, o[3]])
        if not self._over_start and np.linalg.norm(start[:2] - eta[:2]) <= 2 * s.start_tolerance_m:
            self._over_start = True
        if self._over_start:
            return start
        return np.array([start[0], start[1], max(s.takeoff_alt_m, start[2]), start[3]])

    def _phase_climb(self, now, state, fresh):
        s = self.s
        if not fresh:
            return self._send(np.zeros(4), state), None
        eta, nu = state.eta, state.nu
        if self._climb_origin is None:
            self._climb_origin = eta.copy()
        start = np.asarray(s.start_eta, float)
        if not self._takeoff_alt_reached and eta[2] >= s.takeoff_alt_m - s.start_tolerance_m:
            self._takeoff_alt_reached = True
        target = self._climb_target(eta)
        airborne = eta[2] > 0.3
        mu = self.approach.step(eta, nu, target, self._last_mu, estimate=airborne)
        while self.approach.events:
            self._log(self.approach.events.pop(0))
        if not airborne:
            mu[[0, 1, 3]] = 0.0  # straight up off the ground
        ms = self._command(mu, state, float(self.approach.observer.d_hat[2]) if airborne else 0.0)
        if self.phase is not Phase.CLIMB:
            return ms, None
        self._progress(
            now,
            f"climb: at {np.round(eta, 2).tolist()} nu {np.round(nu, 2).tolist()}, "
            f"target {np.round(target, 2).tolist()}, command {np.round(self._last_mu, 2).tolist()}",
        )
        near = (
            self._takeoff_alt_reached
            and np.linalg.norm(start[:3] - eta[:3]) <= s.start_tolerance_m
            and abs(wrap_pi(start[3] - eta[3])) <= s.start_tolerance_rad
            and np.linalg.norm(nu[:3]) <= s.start_speed_m_s
        )
        if near:
            self._at_start_since = self._at_start_since if self._at_start_since is not None else now
            if now - self._at_start_since >= s.start_dwell_s:
                self._begin_tracking(now)
        else:
            self._at_start_since = None
        if self.phase is Phase.CLIMB and now - self._phase_t0 > s.start_timeout_s:
            dist = float(np.linalg.norm(start[:3] - eta[:3]))
            if dist <= 1.0:
                self._log(
                    f"warning: start not settled within {s.start_timeout_s:g} s ({dist:.2f} m off); "
                    "starting the scenario anyway"
                )
                self._begin_tracking(now)
            else:
                self._stop(
                    StopReason.REFUSED,
                    f"could not reach the start {start.tolist()} within {s.start_timeout_s:g} s ({dist:.2f} m off)",
                    hold=True,
                )
        return ms, None

    def _begin_tracking(self, now):
        self._t_start = now
        self._announce_scenario_time(0.0)
        self.stack.reset()
        self.stack.notify_sent(self._last_mu)
        self._log(f"at the start; flying the scenario for {self.s.duration_s:g} s with {self.controller}")
        self._enter(Phase.TRACK)

    def _announce_scenario_time(self, t: float) -> None:
        """Tell a simulated vehicle the scenario clock (t = 0 now, then ~1 Hz against loss)."""
        self.session.send_scenario_time(t)
        self._next_scenario_time_s = math.floor(t) + 1.0

    _next_scenario_time_s = math.inf

    def _phase_track(self, now, state, fresh):
        t = now - self._t_start
        if t >= self._next_scenario_time_s:
            self._announce_scenario_time(t)
        if t >= self.s.duration_s:
            self._log(f"scenario done after {t:.1f} s")
            self._stop(StopReason.COMPLETED, f"flew {self.s.duration_s:g} s of the scenario", hold=True)
            return self._send(np.zeros(4), state), None
        if not fresh:
            zero = np.zeros(4)
            ms = self._send(zero, state)
            self.stack.notify_sent(self._last_mu, t)  # the dead-time predictor counts it
            if state is not None and state.finite:
                ref = self.stack.reference.sample(t - self._state_age_s(now, state))
                z4 = np.zeros(4)
                self._append_trace(t, state, _SentStep(self._last_mu, z4, z4, z4, z4, ref.eta), 0.0)
            return ms, None
        out = self.stack.step(t, state.eta, state.nu, self._state_age_s(now, state))
        ms = self._command(out.mu, state, float(out.d_hat_observer[2] + out.d_hat_adaptive[2]))
        if not np.array_equal(self._last_mu, out.mu):
            self.stack.notify_sent(self._last_mu)
        self._append_trace(t, state, replace(out, mu=self._last_mu.copy()), out.compute_ms)
        self._last_step = out
        return ms, out.compute_ms

    def _state_age_s(self, now, state) -> float:
        """How long before now the state was true: since it arrived, plus its trip over the link."""
        return max(0.0, state.age_s(now)) + self.s.telemetry_latency_s

    def _phase_hold(self, now, state, fresh):
        ms = 0.0 if (self.s.land and self.handback.shown) else self._send(np.zeros(4), state)
        self._settle_hold(now)
        return ms, None

    def _settle_hold(self, now) -> None:
        outcome = self.handback.step(now)
        if outcome is None:
            return
        if not outcome.ok:
            self._message += f"; {outcome.detail}"
            if self._reason is StopReason.COMPLETED:
                self._reason = StopReason.REFUSED
        self._enter(Phase.DONE)

    def _phase_done(self, now, state, fresh):
        return 0.0, None

    # -- transitions and safety --
    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self._phase_t0 = self.clock.now()
        self._request = None
        self._retry_at = None
        self._backoff_s = 1.0
        if phase is Phase.CLIMB:
            self._climb_origin = None
            self._over_start = False
            self._next_progress_s = self.clock.now() + 1.0
            self.approach.reset()
            self._at_start_since = None
        self._event(f"phase {phase.value}")

    def _stop(self, reason: StopReason, message: str, hold: bool) -> None:
        if self._reason is None:
            self._reason = reason
            self._message = message
        level = "" if reason is StopReason.COMPLETED else "stopping: "
        self._log(level + message)
        if hold and self._touched and self.session.armed:
            self._enter(Phase.HOLD)
            self._request_hold()
        else:
            self._enter(Phase.DONE)

    def _request_hold(self) -> None:
        """Enter HOLD (without resetting the phase's state when degraded) and ask for the hand-back."""
        if self.phase is not Phase.HOLD:
            self.phase = Phase.HOLD
            self._phase_t0 = self.clock.now()
            self._event("phase hold")
        self.handback.request()

    def _link_lost(self, now: float) -> None:
        hb_age = self.session.heartbeat_age_s(now)
        if self.phase is not Phase.DONE and self.session.target_system is not None and self._touched:
            try:  # best effort: if only the downlink died, the vehicle still hears these
                self._send(np.zeros(4), self.session.vehicle_state())
                self.session.set_mode(self.handback.mode)
            except Exception:  # noqa: BLE001 - the link is already gone; nothing more to do
                pass
        self._reason = StopReason.LINK_LOST
        self._message = (
            f"vehicle heartbeat lost: nothing from {self.session.target_system}/"
            f"{self.session.target_component} on {self.session.url} for {hb_age:.1f} s "
            f"(limit {self.s.heartbeat_timeout_s:g} s)"
            + ("; the vehicle closed the connection" if getattr(self.session.connection, "peer_closed", False) else "")
            + "; stopped commanding"
        )
        self._log("error: " + self._message)
        self._enter(Phase.DONE)

    def _check_takeover(self) -> bool:
        if self.phase not in (Phase.ARM, Phase.TAKEOFF, Phase.CLIMB, Phase.TRACK) or not self._engaged:
            return False
        ap = self.session.autopilot
        mode = self.session.mode
        if mode != ap.tracking_mode:
            why = f"vehicle left {ap.tracking_mode} (now {mode})"
        elif self._armed_seen and not self.session.armed:
            why = "vehicle disarmed"
        else:
            return False
        self._reason = StopReason.PILOT_TAKEOVER
        self._message = f"{why}: pilot or failsafe took over; the companion stopped commanding"
        self._log(self._message)
        self._enter(Phase.DONE)
        return True

    def _watch_staleness(self, fresh: bool, age: float, now: float) -> None:
        commanding = self.phase in (Phase.ENGAGE, Phase.ARM, Phase.CLIMB, Phase.TRACK, Phase.HOLD)
        if not fresh and self._stale_since is None and commanding:
            self._stale_since = now
            shown = "none yet" if not math.isfinite(age) else f"{age:.2f} s old"
            self._log(f"warning: telemetry stale ({shown}, limit {self.s.stale_after_s:g} s): commanding zero velocity")
        elif fresh and self._stale_since is not None:
            self._log(f"telemetry fresh again after {now - self._stale_since:.2f} s: resuming")
            self._stale_since = None
            # the observers difference momentum between periods: a gap is not one period
            self.approach.observer.restart()
            observer = getattr(self.stack, "observer", None)
            if observer is not None:
                observer.restart()
        if self.phase in (Phase.ARM, Phase.TAKEOFF, Phase.CLIMB, Phase.TRACK):
            hb = self.session.heartbeat
            verdict = self.safety.stale_verdict(self._stale_since, now, hb.t_s if hb is not None else math.inf)
            if verdict is not None:
                self._stop(StopReason.SAFETY_STOP, verdict, hold=True)

    # -- output --
    def _command(self, mu, state, d_hat_z: float = 0.0) -> float:
        """A flight command: clamped, kept above the floor and inside the geofence, then sent.
        `d_hat_z`: the vertical disturbance the controller cancels (the floor judges the motion the
        command makes, not its sign). A command the fence refuses is replaced by zero velocity
        and the flight ends in a hold."""
        mu = np.asarray(mu, float)
        mu = np.clip(np.where(np.isfinite(mu), mu, 0.0), -self.mu_max, self.mu_max)
        mu = self.safety.clamp_floor(mu, state.eta, d_hat_z, self._damping_z, float(state.nu[2]))
        mu = np.clip(mu, -self.mu_max, self.mu_max)
        breach = self.safety.fence_breach(mu, state.eta, state.nu)
        if breach is not None:
            ms = self._send(np.zeros(4), state)
            self._stop(StopReason.SAFETY_STOP, "geofence: " + breach, hold=True)
            return ms
        return self._send(mu, state)

    def _send(self, mu, state) -> float:
        """Clamp, refuse non-finite, convert at the boundary and send; -> send time in ms."""
        t0 = self.perf()
        mu = np.asarray(mu, float)
        if not np.all(np.isfinite(mu)):
            if not self._nonfinite_warned:
                self._log(f"error: non-finite command {mu.tolist()} replaced by zero velocity")
                self._nonfinite_warned = True
            mu = np.zeros(4)
        mu = np.clip(mu, -self.mu_max, self.mu_max)
        if self.session.autopilot is Autopilot.PX4:
            sp = setpoint_body_ned_from_mu(mu)
        else:
            psi = state.eta[3] if state is not None and state.finite else None
            if psi is None:
                mu = np.zeros(4)
                psi = 0.0
            sp = setpoint_local_ned_from_mu(mu, psi)
        self._touched = True
        self.session.send_setpoint(sp)
        self._sent_age_s = self.clock.now() - state.t_s if state is not None else math.inf
        self._last_mu = mu
        return (self.perf() - t0) * 1e3

    def _append_trace(self, t, state, step, step_ms) -> None:
        """A trace row; a failing spool (full disk) is warned about once and flown through."""
        self.trace.append(t, state.eta, state.nu, step, None, step_ms)
        self._check_spool()

    def _check_spool(self) -> None:
        # the writer thread meets a full disk when it gets a batch, maybe only after the flight
        if self.trace.spool_error is not None and not self._spool_warned:
            self._spool_warned = True
            self._log(
                f"warning: cannot write the trace to disk ({self.trace.spool_error}); "
                "the flight goes on, rows kept in memory"
            )

    def _publish(self, now, state, age, w0) -> None:
        if not self._sink_ok:
            return
        try:
            self.sink.publish(self._sample(now, state, age, w0))
        except Exception as exc:  # noqa: BLE001 - telemetry is never worth the vehicle
            self._sink_ok = False
            self._log(f"warning: telemetry publishing failed ({type(exc).__name__}: {exc}); flying on without it")

    def _sample(self, now, state, age, w0) -> StepSample:
        tracking = self.phase is Phase.TRACK and self._t_start is not None
        sample = step_sample(
            vehicle_id=self.s.vehicle_id,
            seq=self._seq,
            t_s=(now - self._t_start) if self._t_start is not None else 0.0,
            state=state,
            step=self._last_step if tracking else None,
            mu_sent=self._last_mu,
            start_eta=self.s.start_eta,
            loop_ms=(self.perf() - w0) * 1e3,
            age_s=age,
            controller=self.controller,
            status=self.phase.value if self._stale_since is None else f"{self.phase.value}:stale",
            mode=self.session.mode,
            armed=self.session.armed,
        )
        self._seq += 1
        return sample

    def _progress(self, now: float, text: str) -> None:
        """A progress line at most every 2 s (waiting phases, the climb)."""
        if now >= self._next_progress_s:
            self._next_progress_s = now + 2.0
            self._log(text)

    def _log(self, text: str) -> None:
        self._event(text)
        try:
            self._log_fn(text)
        except Exception:  # noqa: BLE001 - a closed stdout must not end the flight; the event is kept
            pass

    def _event(self, text: str) -> None:
        self.events.append(f"{self.clock.now():9.3f} {text}")
