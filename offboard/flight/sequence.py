"""The flight's phases, the transitions between them and how a flight ends.

    PX4:        PREFLIGHT -> STREAM (zero setpoints > 1 s) -> ENGAGE (OFFBOARD) -> ARM -> CLIMB -> TRACK -> HOLD
    ArduPilot:  PREFLIGHT -> ENGAGE (GUIDED) -> ARM -> TAKEOFF (NAV_TAKEOFF) -> CLIMB -> TRACK -> HOLD

TRANSITIONS lists each phase's course forward; besides those, a stop leaves any phase for
HOLD (the vehicle was touched and is armed) or DONE. The phases themselves are PhaseStep
objects (flight/phases.py, climb.py, track.py) that the loop installs in the Sequence.

    Sequence(clock, session, handback, log, output)
      .install(table)              Phase -> PhaseStep
      .step(now, state, fresh)     the current phase's period -> (send ms, compute ms or None)
      .enter(phase)                the phase's pending request and back-off reset, its enter() run
      .stop(reason, message, hold) end the flight, in a hold when there is one to ask for; the
                                   first reason given is the flight's
      .end(reason, message)        end now with this reason, nothing more commanded
      .command(mu, state, d_hat_z) a flight command; one the geofence refuses stops in a hold
"""

from __future__ import annotations

import enum

from offboard.flight.result import StopReason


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


TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.PREFLIGHT: (Phase.STREAM, Phase.ENGAGE),  # STREAM on PX4 only
    Phase.STREAM: (Phase.ENGAGE,),
    Phase.ENGAGE: (Phase.ARM, Phase.CLIMB),  # CLIMB: the vehicle was armed already (takeover)
    Phase.ARM: (Phase.TAKEOFF, Phase.CLIMB),  # TAKEOFF on ArduPilot only
    Phase.TAKEOFF: (Phase.CLIMB,),
    Phase.CLIMB: (Phase.TRACK,),
    Phase.TRACK: (),  # the scenario's end is a stop
    Phase.HOLD: (Phase.DONE,),
    Phase.DONE: (),
}
STOPPED = (Phase.HOLD, Phase.DONE)  # where a stop leads from any phase


class PhaseStep:
    """One phase: `enter()` as the flight enters it, `step()` once a period while it lasts."""

    def enter(self) -> None:
        pass

    def step(self, now_s: float, state, fresh: bool) -> tuple[float, float | None]:
        """-> (send time ms, controller compute time ms or None)."""
        raise NotImplementedError


class Sequence:
    def __init__(self, clock, session, handback, log, output):
        self.clock = clock
        self.session = session
        self.handback = handback
        self.log = log
        self.output = output
        self._table: dict[Phase, PhaseStep] = {}
        self.phase = Phase.PREFLIGHT
        self.phase_t0 = 0.0
        self.reason: StopReason | None = None
        self.message = ""
        # the current phase's pending command or mode request, and when to ask again after a refusal
        self.request = None
        self.retry_at: float | None = None
        self.backoff_s = 1.0
        # what the flight has established so far
        self.t_ready0 = 0.0  # clock time the start checks began (the ready timeout counts from it)
        self.engaged = False  # heartbeat confirmed the tracking mode
        self.armed_seen = False
        self.takeoff_alt_reached = False
        self.t_start: float | None = None  # clock time of scenario t = 0

    def install(self, table: dict[Phase, PhaseStep]) -> None:
        missing = set(Phase) - set(table)
        if missing:
            raise ValueError(f"no step for the phases {sorted(p.value for p in missing)}")
        self._table = dict(table)

    def step(self, now_s: float, state, fresh: bool) -> tuple[float, float | None]:
        return self._table[self.phase].step(now_s, state, fresh)

    def enter(self, phase: Phase) -> None:
        self.phase = phase
        self.phase_t0 = self.clock.now()
        self.request = None
        self.retry_at = None
        self.backoff_s = 1.0
        self._table[phase].enter()
        self.log.event(f"phase {phase.value}")

    def stop(self, reason: StopReason, message: str, hold: bool) -> None:
        if self.reason is None:
            self.reason = reason
            self.message = message
        level = "" if reason is StopReason.COMPLETED else "stopping: "
        self.log(level + message)
        if hold and self.output.touched and self.session.armed:
            self.enter(Phase.HOLD)
            self.request_hold()
        else:
            self.enter(Phase.DONE)

    def end(self, reason: StopReason, message: str, level: str = "") -> None:
        """The flight is over whatever was said before (the link is gone, a pilot has the vehicle)."""
        self.reason = reason
        self.message = message
        self.log(level + message)
        self.enter(Phase.DONE)

    def request_hold(self) -> None:
        """Enter HOLD (without resetting the phase's state when degraded) and ask for the hand-back."""
        if self.phase is not Phase.HOLD:
            self.phase = Phase.HOLD
            self.phase_t0 = self.clock.now()
            self.log.event("phase hold")
        self.handback.request()

    def settle_hold(self, now_s: float) -> None:
        """Follow the hand-back; DONE once it is settled (or refused: then the flight did not complete)."""
        outcome = self.handback.step(now_s)
        if outcome is None:
            return
        if not outcome.ok:
            self.message += f"; {outcome.detail}"
            if self.reason is StopReason.COMPLETED:
                self.reason = StopReason.REFUSED
        self.enter(Phase.DONE)

    def command(self, mu, state, d_hat_z: float = 0.0) -> float:
        """A flight command through the output; -> send time in ms."""
        ms, breach = self.output.command(mu, state, d_hat_z)
        if breach is not None:
            self.stop(StopReason.SAFETY_STOP, "geofence: " + breach, hold=True)
        return ms
