"""The phases around the flown part: the start (preflight, stream, engage, arm, take-off) and
the end (hold, done). Each is a PhaseStep; climb.py and track.py hold the two that fly.

Before anything is sent (only our heartbeat and the stream requests go out): a vehicle that is
armed or already in OFFBOARD/GUIDED is refused unless `takeover`, a disarmed one unless `arm`
(StopReason.NOT_ENGAGED). PREFLIGHT waits for telemetry, refuses a start too far away, below
the floor or outside the geofence, and waits while the autopilot reports its pre-arm checks
failing (SYS_STATUS); ENGAGE and ARM retry what the autopilot refuses for now (booting: EKF,
GPS) with a backoff until `ready_timeout_s`. HOLD hands the vehicle back where it holds
without a pilot (flight/handback.py), then the flight is DONE.
"""

from __future__ import annotations

import numpy as np

from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase, PhaseStep
from offboard.link import codec
from offboard.link.session import Autopilot, RequestState

PREARM_GRACE_S = 15.0  # wait this long for SYS_STATUS pre-arm health before letting the autopilot judge

# the autopilot refuses for now (booting, pre-arm checks) or did not answer: worth another try
RETRYABLE_RESULTS = (None, 1, 4)  # no ACK, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_FAILED


class Preflight(PhaseStep):
    """Nothing moves: telemetry, the start checks, and the autopilot's own readiness."""

    def __init__(self, seq, session, clock, settings, safety, log):
        self.seq = seq
        self.session = session
        self.clock = clock
        self.s = settings
        self.safety = safety
        self.log = log

    def begin(self) -> bool:
        """Before the first period: refuse a vehicle the companion may not fly, ask for the
        telemetry streams and enter PREFLIGHT. False: refused, the flight is over."""
        s = self.s
        ses = self.session
        autopilot = ses.autopilot
        if autopilot is None:
            raise RuntimeError("session has no vehicle: wait_for_vehicle() first")
        self.log(
            f"vehicle {ses.target_system}/{ses.target_component}: {autopilot.value}, "
            f"mode {ses.mode}, {'armed' if ses.armed else 'disarmed'}"
        )
        refusal = self.safety.engage_refusal(ses.armed, ses.mode, autopilot.tracking_mode, s.arm, s.takeover)
        if refusal is not None:
            self.seq.stop(StopReason.NOT_ENGAGED, "refused to start: " + refusal, hold=False)
            return False
        if ses.armed or ses.mode == autopilot.tracking_mode:
            self.log(f"--takeover: engaging a vehicle {'armed' if ses.armed else 'disarmed'} in {ses.mode}")
        for msg_id in (codec.MSG_ID_LOCAL_POSITION_NED, codec.MSG_ID_ATTITUDE):
            ses.request_message_interval(msg_id, s.stream_rate_hz)
        for msg_id in s.quiet_streams:
            ses.stop_message(msg_id)
        self.seq.t_ready0 = self.clock.now()
        self.seq.enter(Phase.PREFLIGHT)
        return True

    def step(self, now_s, state, fresh):
        s = self.s
        seq = self.seq
        waited = now_s - seq.t_ready0
        if waited > s.ready_timeout_s:
            what = (
                "no fresh LOCAL_POSITION_NED + ATTITUDE"
                if not fresh
                else "the autopilot still reports its pre-arm checks failing"
            )
            seq.stop(StopReason.REFUSED, f"vehicle not ready within {s.ready_timeout_s:g} s: {what}", hold=False)
            return 0.0, None
        if not fresh:
            self.log.progress(now_s, f"waiting for telemetry ({waited:.0f} s of {s.ready_timeout_s:g} s)")
            return 0.0, None
        refusal = self.safety.start_refusal(state.eta, s.start_eta)
        if refusal is not None:
            seq.stop(StopReason.NOT_ENGAGED, "refused to start: " + refusal, hold=False)
            return 0.0, None
        prearm = getattr(self.session, "prearm_ok", None)
        if prearm is False and not self.session.armed:
            if waited < PREARM_GRACE_S:
                self.log.progress(
                    now_s,
                    f"waiting for the vehicle's pre-arm checks ({waited:.0f} s of "
                    f"{PREARM_GRACE_S:g} s, then arming is tried: the autopilot decides)",
                )
                return 0.0, None
            # ArduCopter can keep the SYS_STATUS pre-arm bit unhealthy in a mode it is not armed in
            # (STABILIZE) while GUIDED arms at once. The autopilot runs its own checks on the arm
            # command, and ENGAGE/ARM retry its refusals until ready_timeout_s.
            self.log(
                f"pre-arm checks still reported failing after {waited:.0f} s: asking the autopilot "
                "(it refuses an arm that is not safe; refusals are retried)"
            )
        if waited > 1.0:
            self.log(f"vehicle ready after {waited:.1f} s")
        seq.enter(Phase.STREAM if self.session.autopilot is Autopilot.PX4 else Phase.ENGAGE)
        return 0.0, None


class Stream(PhaseStep):
    """PX4: zero setpoints for a while before OFFBOARD is asked for (it refuses it otherwise)."""

    def __init__(self, seq, output, settings):
        self.seq = seq
        self.output = output
        self.s = settings

    def step(self, now_s, state, fresh):
        ms = self.output.send(np.zeros(4), state)
        if now_s - self.seq.phase_t0 >= self.s.stream_before_engage_s:
            self.seq.enter(Phase.ENGAGE)
        return ms, None


def retry_or_stop(seq, settings, log, now_s: float, what: str, result, detail: str) -> None:
    """A temporary refusal while the autopilot boots (EKF, GPS, pre-arm checks): ask again
    with a growing pause until the ready timeout; anything else ends the flight."""
    left = seq.t_ready0 + settings.ready_timeout_s - now_s
    if result in RETRYABLE_RESULTS and left > seq.backoff_s:
        log(
            f"vehicle refused {what} for now ({detail}); retrying in {seq.backoff_s:.0f} s "
            f"({now_s - seq.t_ready0:.0f} s of {settings.ready_timeout_s:g} s)"
        )
        seq.retry_at = now_s + seq.backoff_s
        seq.backoff_s = min(2 * seq.backoff_s, 5.0)
        seq.request = None
        return
    seq.stop(StopReason.REFUSED, f"vehicle refused {what}: {detail}", hold=False)


class Engage(PhaseStep):
    """Ask for the tracking mode (OFFBOARD/GUIDED) until the heartbeat shows it."""

    def __init__(self, seq, session, output, settings, log):
        self.seq = seq
        self.session = session
        self.output = output
        self.s = settings
        self.log = log

    def step(self, now_s, state, fresh):
        seq = self.seq
        ap = self.session.autopilot
        ms = self.output.send(np.zeros(4), state) if ap is Autopilot.PX4 else 0.0
        if seq.request is None:
            if self.session.mode == ap.tracking_mode:
                self._engaged()
                return ms, None
            if seq.retry_at is None or now_s >= seq.retry_at:
                self.output.mark_touched()
                seq.request = self.session.set_mode(ap.tracking_mode)
        elif seq.request.state is RequestState.DONE:
            self._engaged()
        elif seq.request.state is RequestState.FAILED:
            retry_or_stop(
                seq, self.s, self.log, now_s, f"{ap.tracking_mode}", seq.request.command.result, seq.request.detail
            )
        return ms, None

    def _engaged(self) -> None:
        seq = self.seq
        seq.engaged = True
        self.log(f"vehicle in {self.session.mode}")
        if self.session.armed:
            seq.armed_seen = True
            seq.enter(Phase.CLIMB)
        else:
            seq.enter(Phase.ARM)


class Arm(PhaseStep):
    """Arm (retrying a temporary refusal) until the heartbeat shows it; ArduPilot then takes off."""

    def __init__(self, seq, session, output, settings, log):
        self.seq = seq
        self.session = session
        self.output = output
        self.s = settings
        self.log = log

    def step(self, now_s, state, fresh):
        seq = self.seq
        s = self.s
        ap = self.session.autopilot
        ms = self.output.send(np.zeros(4), state) if ap is Autopilot.PX4 else 0.0
        if seq.request is None and not self.session.armed:
            if seq.retry_at is not None and now_s < seq.retry_at:
                return ms, None
            self.output.mark_touched()
            seq.request = self.session.arm()
        if self.session.armed:
            seq.armed_seen = True
            self.log("armed")
            if ap is Autopilot.ARDUPILOT:
                seq.enter(Phase.TAKEOFF)
                seq.request = self.session.takeoff(s.takeoff_alt_m)
                self.log(f"takeoff to {s.takeoff_alt_m:g} m")
            else:
                seq.enter(Phase.CLIMB)
        elif seq.request.state is RequestState.FAILED:
            retry_or_stop(seq, s, self.log, now_s, "to arm", seq.request.result, seq.request.detail)
        elif seq.request.state is RequestState.DONE and now_s - seq.request.last_sent_s > s.arm_confirm_s:
            seq.stop(StopReason.REFUSED, "arm was acknowledged but the heartbeat never showed armed", hold=False)
        return ms, None


class Takeoff(PhaseStep):
    """ArduPilot's NAV_TAKEOFF: velocity setpoints would cancel it, so none are sent here."""

    def __init__(self, seq, settings):
        self.seq = seq
        self.s = settings

    def step(self, now_s, state, fresh):
        seq = self.seq
        s = self.s
        if seq.request.state is RequestState.FAILED:
            seq.stop(StopReason.REFUSED, f"vehicle refused NAV_TAKEOFF: {seq.request.detail}", hold=True)
        elif fresh and state.eta[2] >= s.takeoff_alt_m - max(0.15, 0.1 * s.takeoff_alt_m):
            seq.takeoff_alt_reached = True
            seq.enter(Phase.CLIMB)
        elif now_s - seq.phase_t0 > s.takeoff_timeout_s:
            seq.stop(
                StopReason.REFUSED,
                f"takeoff did not reach {s.takeoff_alt_m:g} m within {s.takeoff_timeout_s:g} s",
                hold=True,
            )
        return 0.0, None


class Hold(PhaseStep):
    """Zero velocity while the hand-back settles (none once a commanded landing shows)."""

    def __init__(self, seq, output, settings):
        self.seq = seq
        self.output = output
        self.s = settings

    def step(self, now_s, state, fresh):
        ms = 0.0 if (self.s.land and self.seq.handback.shown) else self.output.send(np.zeros(4), state)
        self.seq.settle_hold(now_s)
        return ms, None


class Done(PhaseStep):
    def step(self, now_s, state, fresh):
        return 0.0, None
