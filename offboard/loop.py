"""The real-time flight loop: read -> estimate -> solve -> send -> publish, every period.

    FlightLoop(clock, session, stack, sink, settings, mu_max, approach,
               safety=SafetyMonitor(limits), stats=FlightStats(rate)).run() -> FlightResult

One periodic cycle drives everything, so setpoints keep streaming while commands wait
for their ACKs and heartbeats: nothing in a period blocks on I/O (the session drains the
socket without waiting, the sink drops rather than waits). A period misses its deadline when
its work runs past it; the next one then runs at once, the grid re-anchored.

The loop is handed its parts and wires the rest from them (offboard/flight/):
- sequence.py, phases.py, climb.py, track.py: the phases and their transitions;
- watch.py with safety.py: the safety checks of every period, before its phase runs (link lost,
  takeover, stale telemetry, a stop request); output.py: every command clamped, kept above the
  floor and inside the geofence, made finite before it reaches the codec (which refuses
  non-finite values as a last line);
- recovery.py: an exception anywhere in a period is logged with its traceback, zero velocity
  and a hold request go out in the same period, then only the minimal hold cycle runs
  (StopReason.INTERNAL_ERROR);
- recorder.py with stats.py and sample.py: the trace, the timing figures and the telemetry
  samples; trace, telemetry and log failures (full disk, closed pipe) are warned about and
  flown through; handback.py: the hold or landing the flight ends in.

Times are on the injected clock (simulated seconds under --speedup); loop_ms and the other
*_ms work times are wall-clock milliseconds. telemetry_age_ms is, for each setpoint sent, the
time from the older of the position/attitude messages it was computed from to the moment it
left (loop clock): from when the autopilot stamped it (time_boot_ms mapped by TIMESYNC), or from
its arrival where no TIMESYNC answer exists. gap.py: a period we did not run (process stalled)
is logged and reported, and after a long one nothing is sent until a fresh heartbeat shows the
vehicle still in our mode.
"""

from __future__ import annotations

import math
import time

from offboard.controllers.approach import ApproachLaw
from offboard.controllers.contract import ControlStackLike
from offboard.flight.climb import Climb
from offboard.flight.events import EventLog
from offboard.flight.gap import GapWatch
from offboard.flight.handback import HandBack
from offboard.flight.output import Output
from offboard.flight.phases import Arm, Done, Engage, Hold, Preflight, Stream, Takeoff
from offboard.flight.recorder import Recorder
from offboard.flight.recovery import FaultRecovery
from offboard.flight.result import FlightResult, StopReason
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.flight.sequence import Phase, Sequence
from offboard.flight.settings import LoopSettings
from offboard.flight.stats import FlightStats
from offboard.flight.track import Track
from offboard.flight.watch import SafetyWatch
from offboard.link.session import VehicleSession

__all__ = ["FlightLoop", "FlightResult", "LoopSettings", "Phase", "StopReason"]


class FlightLoop:
    MAX_FAULTS = 5  # exceptions in the minimal hold cycle before the loop gives up

    def __init__(
        self,
        clock,
        session: VehicleSession,
        stack: ControlStackLike,
        sink,
        settings: LoopSettings,
        mu_max,
        approach: ApproachLaw,
        log=None,
        perf=time.perf_counter,
        safety: SafetyMonitor | None = None,
        stats: FlightStats | None = None,
        live=None,
    ):
        """live: a flight/live.py LiveControl (`run --live`); the stack then tracks its reference."""
        self.clock = clock
        self.session = session
        self.stack = stack
        self.s = settings
        self.approach = approach
        self.perf = perf
        self.safety = safety or SafetyMonitor(SafetyLimits())
        self.log = EventLog(clock, log)
        self.stats = stats or FlightStats(settings.rate_hz, float(getattr(clock, "speedup", 1.0)))
        self.controller = stack.kind.value
        self.recorder = Recorder(settings, self.controller, sink, self.stats, self.log)
        damping_z = float(approach.xi[15])  # xi16: vertical damping of eq. (4)
        self.output = Output(session, clock, mu_max, damping_z, self.safety, self.log, perf)
        self.handback = HandBack(
            session, clock, settings.land, settings.hold_settle_s, settings.land_timeout_s, log=self.log
        )
        seq = self.sequence = Sequence(clock, session, self.handback, self.log, self.output)
        self.preflight = Preflight(seq, session, clock, settings, self.safety, self.log)
        self.live = live
        self.track = Track(seq, session, stack, self.output, self.recorder, settings, self.log, live)
        seq.install(
            {
                Phase.PREFLIGHT: self.preflight,
                Phase.STREAM: Stream(seq, self.output, settings),
                Phase.ENGAGE: Engage(seq, session, self.output, settings, self.log),
                Phase.ARM: Arm(seq, session, self.output, settings, self.log),
                Phase.TAKEOFF: Takeoff(seq, settings),
                Phase.CLIMB: Climb(seq, self.output, approach, settings, clock, self.log, self.track),
                Phase.TRACK: self.track,
                Phase.HOLD: Hold(seq, self.output, settings),
                Phase.DONE: Done(),
            }
        )
        self.watch = SafetyWatch(
            self.safety, session, settings, seq, self.output, self.log, on_fresh_again=self._restart_observers
        )
        self.gap = GapWatch(session, settings, seq, self.output, self.log, on_resume=self._restart_observers)
        self.output.held_back = lambda: self.gap.stalled_in_period(self.clock.now())
        self.recovery = FaultRecovery(session, settings, seq, self.output, self.log, self.MAX_FAULTS)

    # -- public --
    @property
    def phase(self) -> Phase:
        return self.sequence.phase

    @property
    def events(self) -> list[str]:
        return self.log.events

    @property
    def trace(self):
        return self.recorder.trace

    def request_stop(self) -> None:
        """Ask for an orderly stop (signal handlers call this): zero velocity, hold, exit."""
        self.watch.request_stop()

    def timing(self) -> dict:
        return self.recorder.timing()

    def run(self) -> FlightResult:
        if not self.preflight.begin():
            return self._result()
        period = self.s.period_s
        deadline = self.clock.now()
        while self.sequence.phase is not Phase.DONE:
            w0 = self.perf()
            self.gap.begin(self.clock.now())  # before the read: a gap in our own running is seen first
            self.output.new_period()
            in_track = self.sequence.phase is Phase.TRACK
            try:
                if self.recovery.degraded:
                    _age, send_ms, compute_ms, stale = self.recovery.minimal_cycle()
                else:
                    _age, send_ms, compute_ms, stale = self._cycle(w0)
            except Exception as exc:  # noqa: BLE001 - any fault must end in a hold, never a frozen setpoint
                self.recovery.on_exception(exc)
                _age, send_ms, compute_ms, stale = math.inf, 0.0, None, True
            work_ms = (self.perf() - w0) * 1e3
            deadline += period
            now = self.clock.now()
            missed = now > deadline
            self.recorder.record(in_track, missed, work_ms, send_ms, compute_ms, stale, self.output.sent_age_s)
            if missed:
                deadline = now  # run the next period at once, re-anchored
            else:
                self.clock.sleep_until(deadline)
        return self._result()

    # -- one period --
    def _cycle(self, w0: float):
        """-> (telemetry age s, send ms, compute ms or None, stale?)"""
        read = self.session.update()
        now = self.clock.now()
        if self.gap.stalled_in_period(now):
            # stopped after this period began (its read may predate the stop): a gap like any other,
            # and what waited in the socket meanwhile is read before any verdict on the link
            self.gap.begin(now)
            read = self.session.update()
        self.gap.drained(now, read)
        for text in self.session.pop_status_texts():
            self.log(f"vehicle says: {text.text}")
        state = self.session.vehicle_state()
        age = state.age_s(now) if state is not None else math.inf
        # a stamped state's age includes its trip over the link: stale is lateness beyond that
        late = age - (self.s.telemetry_latency_s if state is not None and state.stamped else 0.0)
        fresh = state is not None and late <= self.s.stale_after_s and state.finite
        if self.gap.check(now):
            return age, 0.0, None, True
        if self.watch.check(now, age, fresh):
            return age, 0.0, None, not fresh
        send_ms, compute_ms = self.sequence.step(now, state, fresh)
        if self.live is not None and self.sequence.phase is not Phase.TRACK:
            self.live.refuse_pending(f"the vehicle is not live ({self.sequence.phase.value})")
        self.recorder.publish(lambda: self._sample_fields(now, state, age, w0))
        return age, send_ms, compute_ms, not fresh

    def _restart_observers(self) -> None:
        # the observers difference momentum between periods: a gap is not one period
        self.approach.observer.restart()
        if self.stack.observer is not None:
            self.stack.observer.restart()

    def _sample_fields(self, now, state, age, w0) -> dict:
        seq = self.sequence
        tracking = seq.phase is Phase.TRACK and seq.t_start is not None
        status = seq.phase.value if self.watch.stale_since is None else f"{seq.phase.value}:stale"
        return dict(
            t_s=(now - seq.t_start) if seq.t_start is not None else 0.0,
            state=state,
            step=self.track.last_step if tracking else None,
            mu_sent=self.output.last_mu,
            loop_ms=(self.perf() - w0) * 1e3,
            age_s=age,
            status=status,
            mode=self.session.mode,
            armed=self.session.armed,
        )

    def _result(self) -> FlightResult:
        trace = self.recorder.close()
        seq = self.sequence
        timing = self.timing()
        timing["gaps"] = self.gap.report()  # -> results.json
        if self.live is not None:
            self.live.refuse_pending("the flight is over")
            timing["live"] = self.live.summary()
        return FlightResult(seq.reason or StopReason.COMPLETED, seq.message, trace, timing, self.log.events)
