"""The real-time flight loop: read -> estimate -> solve -> send -> publish, every period.

    FlightLoop(clock, session, stack, sink, settings).run() -> FlightResult

One periodic cycle drives everything, so setpoints keep streaming while commands wait
for their ACKs and heartbeats: nothing in a period blocks on I/O (the session drains the
socket without waiting, the sink drops rather than waits). The phases:

    PX4:        STREAM (zero setpoints > 1 s) -> ENGAGE (OFFBOARD) -> ARM -> CLIMB -> TRACK -> HOLD
    ArduPilot:  ENGAGE (GUIDED) -> ARM -> TAKEOFF (NAV_TAKEOFF) -> CLIMB -> TRACK -> HOLD

CLIMB flies to the takeoff altitude, then to the scenario's start eta0 with a bounded
P velocity law plus the momentum observer's disturbance estimate (controllers/approach.py:
the SITL plant applies its disturbance from lift-off, and a pure P law would hover metres
off the start). Scenario time t = 0 when
the start is reached. HOLD asks for AUTO.LOITER / LOITER (AUTO.LAND / LAND with land=True)
and streams zero velocity until the heartbeat shows it.

Safety, checked every period before anything is sent:
- telemetry older than `stale_after_s` (or non-finite): zero velocity and a warning;
  normal commanding resumes when it is fresh again;
- no vehicle heartbeat for `heartbeat_timeout_s`: one zero setpoint and a hold request
  (best effort), then stop with StopReason.LINK_LOST;
- the vehicle leaves OFFBOARD/GUIDED or disarms after we engaged it (pilot took over, or a
  failsafe): stop commanding at once, StopReason.PILOT_TAKEOVER;
- every command is clamped to +-mu_max and a non-finite one is replaced by zero before it
  reaches the codec (which refuses non-finite values as a last line);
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
from dataclasses import dataclass, field, replace

import numpy as np

from offboard.controllers.approach import ApproachLaw
from offboard.controllers.stack import ControlStack
from offboard.experiment.metrics import percentiles
from offboard.experiment.trace import Trace
from offboard.frames import setpoint_body_ned_from_mu, setpoint_local_ned_from_mu, wrap_pi
from offboard.link import codec
from offboard.link.session import Autopilot, RequestState, VehicleSession
from offboard.telemetry.sink import StepSample


class Phase(enum.Enum):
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
    REFUSED = 5          # the vehicle refused or never confirmed a step of the sequence
    INTERRUPTED = 130

    @property
    def exit_code(self) -> int:
        return self.value


@dataclass(frozen=True)
class LoopSettings:
    rate_hz: float = 30.0
    duration_s: float = 60.0                       # scenario seconds to fly
    start_eta: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0)   # eta0 [x_m, y_m, z_m, psi_rad] (ENU)
    takeoff_alt_m: float = 1.0
    stale_after_s: float = 0.3
    heartbeat_timeout_s: float = 3.0
    stream_before_engage_s: float = 1.2            # PX4 wants > 1 s of setpoints before OFFBOARD
    arm_confirm_s: float = 3.0                     # heartbeat must show armed this long after the ACK
    start_tolerance_m: float = 0.25
    start_tolerance_rad: float = 0.15
    start_speed_m_s: float = 0.3
    start_dwell_s: float = 0.3
    start_timeout_s: float = 45.0                  # climb + fly to start; then start anyway if within 1 m
    takeoff_timeout_s: float = 30.0
    land: bool = False
    stream_rate_hz: float = 50.0                   # requested LOCAL_POSITION_NED / ATTITUDE rate
    vehicle_id: str = "1"
    trace_spool: str | None = None                  # stream the flight's rows to this CSV (long flights)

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
    def __init__(self, clock, session: VehicleSession, stack: ControlStack, sink, settings: LoopSettings,
                 mu_max, approach: ApproachLaw, log=None, perf=time.perf_counter):
        self.clock = clock
        self.session = session
        self.stack = stack
        self.sink = sink
        self.s = settings
        self.mu_max = np.asarray(mu_max, float)
        self.approach = approach
        self._log_fn = log or (lambda text: None)
        self.perf = perf
        self.controller = stack.kind.value
        self.trace = Trace(self.controller, settings.period_s, spool=settings.trace_spool)
        self.events: list[str] = []
        self.phase = Phase.STREAM
        self._phase_t0 = 0.0
        self._reason: StopReason | None = None
        self._message = ""
        self._stop_requested = False
        self._engaged = False          # heartbeat confirmed the tracking mode
        self._armed_seen = False
        self._request = None           # the pending command or mode request of this phase
        self._t_start = None           # clock time of scenario t = 0
        self._last_mu = np.zeros(4)
        self._stale_since = None
        self._nonfinite_warned = False
        self._climb_origin = None
        self._last_step = None
        self._takeoff_alt_reached = False
        self._at_start_since = None
        self._hold_failed = False
        self._seq = 0
        self._sent_age_s = math.inf
        # per TRACK step
        self._loop_ms: list[float] = []
        self._age_ms: list[float] = []
        self._send_ms: list[float] = []
        self._compute_ms: list[float] = []
        self._misses = 0
        self._steps = 0
        self._stale_steps = 0
        self._all_misses = 0
        self._all_steps = 0

    # -- public --
    def request_stop(self) -> None:
        """Ask for an orderly stop (signal handlers call this): zero velocity, hold, exit."""
        self._stop_requested = True

    def run(self) -> FlightResult:
        s = self.s
        autopilot = self.session.autopilot
        if autopilot is None:
            raise RuntimeError("session has no vehicle: wait_for_vehicle() first")
        self._log(f"vehicle {self.session.target_system}/{self.session.target_component}: {autopilot.value}, "
                  f"mode {self.session.mode}, {'armed' if self.session.armed else 'disarmed'}")
        for msg_id in (codec.MSG_ID_LOCAL_POSITION_NED, codec.MSG_ID_ATTITUDE):
            self.session.request_message_interval(msg_id, s.stream_rate_hz)
        self._enter(Phase.STREAM if autopilot is Autopilot.PX4 else Phase.ENGAGE)
        period = s.period_s
        deadline = self.clock.now()
        while self.phase is not Phase.DONE:
            w0 = self.perf()
            self._sent_age_s = math.inf
            in_track = self.phase is Phase.TRACK
            age_s, send_ms, compute_ms, stale = self._cycle(w0)
            work_ms = (self.perf() - w0) * 1e3
            deadline += period
            now = self.clock.now()
            missed = now > deadline
            self._all_steps += 1
            self._all_misses += missed
            if in_track:
                self._steps += 1
                self._misses += missed
                self._stale_steps += stale
                self._loop_ms.append(work_ms)
                self._send_ms.append(send_ms)
                if math.isfinite(self._sent_age_s):
                    self._age_ms.append(self._sent_age_s * 1e3)
                if compute_ms is not None:
                    self._compute_ms.append(compute_ms)
            if missed:
                deadline = now          # run the next period at once, re-anchored
            else:
                self.clock.sleep_until(deadline)
        return FlightResult(self._reason or StopReason.COMPLETED, self._message, self.trace, self.timing(),
                            self.events)

    def timing(self) -> dict:
        loop = percentiles(self._loop_ms)
        age = percentiles(self._age_ms)
        return {
            "loop_ms": {"median": loop["median"], "p99": loop["p99"], "max": loop["max"]},
            "deadline_misses": int(self._misses),
            "deadline_miss_fraction": self._misses / self._steps if self._steps else float("nan"),
            "telemetry_age_ms": {"median": age["median"], "p99": age["p99"], "max": age["max"]},
            "send_ms": {"p99": percentiles(self._send_ms)["p99"]},
            "compute_ms": {"median": percentiles(self._compute_ms)["median"],
                           "p99": percentiles(self._compute_ms)["p99"]},
            "track_steps": int(self._steps),
            "stale_steps": int(self._stale_steps),
            "loop_steps_all_phases": int(self._all_steps),
            "deadline_misses_all_phases": int(self._all_misses),
            "rate_hz": self.s.rate_hz,
            "speedup": float(getattr(self.clock, "speedup", 1.0)),
        }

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
            self._stop(StopReason.INTERRUPTED, "interrupted by signal", hold=self.session.armed)
            if self.phase is Phase.DONE:
                return age, 0.0, None, not fresh

        handler = getattr(self, f"_phase_{self.phase.value}")
        send_ms, compute_ms = handler(now, state, fresh)
        self._publish(now, state, age, w0)
        return age, send_ms, compute_ms, not fresh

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
            self._request = self.session.set_mode(ap.tracking_mode)
        elif self._request.state is RequestState.DONE:
            self._engaged_now()
        elif self._request.state is RequestState.FAILED:
            self._stop(StopReason.REFUSED, f"vehicle refused {ap.tracking_mode}: {self._request.detail}",
                       hold=False)
        return ms, None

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
        if self._request is None:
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
            self._stop(StopReason.REFUSED, f"vehicle refused to arm: {self._request.detail}", hold=False)
        elif (self._request.state is RequestState.DONE
              and now - self._request.last_sent_s > self.s.arm_confirm_s):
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
            self._stop(StopReason.REFUSED, f"takeoff did not reach {self.s.takeoff_alt_m:g} m within "
                       f"{self.s.takeoff_timeout_s:g} s", hold=True)
        return 0.0, None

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
        if self._takeoff_alt_reached:
            target = start
        else:   # straight up first, holding position and heading
            target = np.array([self._climb_origin[0], self._climb_origin[1], s.takeoff_alt_m, self._climb_origin[3]])
        airborne = eta[2] > 0.3
        mu = self.approach.step(eta, nu, target, self._last_mu, estimate=airborne)
        if not airborne:
            mu[[0, 1, 3]] = 0.0   # straight up off the ground
        ms = self._send(mu, state)
        if now >= self._next_progress_s:
            self._next_progress_s = now + 2.0
            self._log(f"climb: at {np.round(eta, 2).tolist()} nu {np.round(nu, 2).tolist()}, "
                      f"target {np.round(target, 2).tolist()}, command {np.round(mu, 2).tolist()}")
        near = (self._takeoff_alt_reached and np.linalg.norm(start[:3] - eta[:3]) <= s.start_tolerance_m
                and abs(wrap_pi(start[3] - eta[3])) <= s.start_tolerance_rad
                and np.linalg.norm(nu[:3]) <= s.start_speed_m_s)
        if near:
            self._at_start_since = self._at_start_since if self._at_start_since is not None else now
            if now - self._at_start_since >= s.start_dwell_s:
                self._begin_tracking(now)
        else:
            self._at_start_since = None
        if self.phase is Phase.CLIMB and now - self._phase_t0 > s.start_timeout_s:
            dist = float(np.linalg.norm(start[:3] - eta[:3]))
            if dist <= 1.0:
                self._log(f"warning: start not settled within {s.start_timeout_s:g} s ({dist:.2f} m off); "
                          "starting the scenario anyway")
                self._begin_tracking(now)
            else:
                self._stop(StopReason.REFUSED, f"could not reach the start {start.tolist()} within "
                           f"{s.start_timeout_s:g} s ({dist:.2f} m off)", hold=True)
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
            self.stack.notify_sent(self._last_mu)
            if state is not None and state.finite:
                ref = self.stack.reference.sample(t)
                z4 = np.zeros(4)
                self.trace.append(t, state.eta, state.nu, _SentStep(self._last_mu, z4, z4, z4, z4, ref.eta),
                                  None, 0.0)
            return ms, None
        out = self.stack.step(t, state.eta, state.nu)
        ms = self._send(out.mu, state)
        if not np.array_equal(self._last_mu, out.mu):
            self.stack.notify_sent(self._last_mu)
        self.trace.append(t, state.eta, state.nu, replace(out, mu=self._last_mu.copy()), None, out.compute_ms)
        self._last_step = out
        return ms, out.compute_ms

    def _phase_hold(self, now, state, fresh):
        ms = self._send(np.zeros(4), state)
        req = self._request
        if req.state is RequestState.DONE:
            self._log(f"vehicle in {self.session.mode}; handing back")
            self._enter(Phase.DONE)
        elif req.state is RequestState.FAILED:
            self._hold_failed = True
            self._log(f"warning: {req.detail}; vehicle left in {self.session.mode}")
            if self._reason is StopReason.COMPLETED:
                self._reason = StopReason.REFUSED
                self._message += f"; hold refused ({req.detail})"
            self._enter(Phase.DONE)
        return ms, None

    def _phase_done(self, now, state, fresh):
        return 0.0, None

    # -- transitions and safety --
    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self._phase_t0 = self.clock.now()
        self._request = None
        if phase is Phase.CLIMB:
            self._climb_origin = None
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
        if hold and self.session.armed:
            ap = self.session.autopilot
            mode = ap.land_mode if self.s.land else ap.hold_mode
            self._enter(Phase.HOLD)
            self._request = self.session.set_mode(mode)
            self._log(f"requesting {mode}")
        else:
            self._enter(Phase.DONE)

    def _link_lost(self, now: float) -> None:
        hb_age = self.session.heartbeat_age_s(now)
        if self.phase is not Phase.DONE and self.session.target_system is not None:
            try:   # best effort: if only the downlink died, the vehicle still hears these
                self._send(np.zeros(4), self.session.vehicle_state())
                ap = self.session.autopilot
                self.session.set_mode(ap.land_mode if self.s.land else ap.hold_mode)
            except Exception:   # noqa: BLE001 - the link is already gone; nothing more to do
                pass
        self._reason = StopReason.LINK_LOST
        self._message = (f"vehicle heartbeat lost: nothing from {self.session.target_system}/"
                         f"{self.session.target_component} on {self.session.url} for {hb_age:.1f} s "
                         f"(limit {self.s.heartbeat_timeout_s:g} s)"
                         + ("; the vehicle closed the connection" if getattr(self.session.connection, "peer_closed", False)
                            else "") + "; stopped commanding")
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
        commanding = self.phase in (Phase.STREAM, Phase.ENGAGE, Phase.ARM, Phase.CLIMB, Phase.TRACK, Phase.HOLD)
        if not fresh and self._stale_since is None and commanding and self.phase is not Phase.STREAM:
            self._stale_since = now
            shown = "none yet" if not math.isfinite(age) else f"{age:.2f} s old"
            self._log(f"warning: telemetry stale ({shown}, limit {self.s.stale_after_s:g} s): "
                      "commanding zero velocity")
        elif fresh and self._stale_since is not None:
            self._log(f"telemetry fresh again after {now - self._stale_since:.2f} s: resuming")
            self._stale_since = None
            # the observers difference momentum between periods: a gap is not one period
            self.approach.observer.restart()
            observer = getattr(self.stack, "observer", None)
            if observer is not None:
                observer.restart()

    # -- output --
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
        self.session.send_setpoint(sp)
        self._sent_age_s = self.clock.now() - state.t_s if state is not None else math.inf
        self._last_mu = mu
        return (self.perf() - t0) * 1e3

    def _publish(self, now, state, age, w0) -> None:
        eta = tuple(state.eta) if state is not None else (math.nan,) * 4
        nu = tuple(state.nu) if state is not None else (math.nan,) * 4
        tracking = self.phase is Phase.TRACK and self._t_start is not None
        step = self._last_step if tracking else None
        z4 = (0.0,) * 4
        sample = StepSample(
            vehicle_id=self.s.vehicle_id, seq=self._seq,
            t_s=(now - self._t_start) if self._t_start is not None else 0.0,
            eta=eta, nu=nu,
            eta_ref=tuple(step.eta_ref) if step is not None else tuple(self.s.start_eta),
            mu=tuple(float(v) for v in self._last_mu),
            d_hat_observer=tuple(step.d_hat_observer) if step is not None else z4,
            d_hat_adaptive=tuple(step.d_hat_adaptive) if step is not None else z4,
            xi_hat=tuple(step.xi_hat) if step is not None else (),
            solve_ms=float(step.solve_ms) if step is not None else 0.0,
            compute_ms=float(step.compute_ms) if step is not None else 0.0,
            loop_ms=(self.perf() - w0) * 1e3,
            telemetry_age_ms=age * 1e3 if math.isfinite(age) else -1.0,
            controller=self.controller,
            status=self.phase.value if self._stale_since is None else f"{self.phase.value}:stale",
            extra={"mode": self.session.mode, "armed": self.session.armed},
            mu_nmpc=tuple(step.mu_nmpc) if step is not None else (),
            mu_adaptive=tuple(step.mu_adaptive) if step is not None else (),
            iterations=int(step.iterations) if step is not None else -1,
            ok=bool(step.ok) if step is not None else True,
            fallback=step.fallback.value if step is not None else "none",
            link=f"{self.session.mode}{' armed' if self.session.armed else ''}",
        )
        self._seq += 1
        self.sink.publish(sample)

    def _log(self, text: str) -> None:
        self._event(text)
        self._log_fn(text)

    def _event(self, text: str) -> None:
        self.events.append(f"{self.clock.now():9.3f} {text}")
