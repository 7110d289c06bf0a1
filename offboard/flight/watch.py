"""The safety checks of every period, before its phase runs, acting on the SafetyMonitor's verdicts.

- telemetry older than `stale_after_s` (or non-finite): the phases command zero velocity and a
  warning is logged; normal commanding resumes when it is fresh again (the observers restarted:
  a gap is not one period); stale past the monitor's stale limit while heartbeats still
  arrive: hold, StopReason.SAFETY_STOP;
- no vehicle heartbeat for `heartbeat_timeout_s`: one zero setpoint and a hold request
  (best effort), then stop with StopReason.LINK_LOST;
- the vehicle leaves OFFBOARD/GUIDED or disarms after we engaged it (pilot took over, or a
  failsafe): stop commanding at once, StopReason.PILOT_TAKEOVER;
- the autopilot's position no longer valid or accurate (flight/navigation.py): hold,
  StopReason.NAVIGATION_LOST;
- request_stop() (SIGINT/SIGTERM): zero velocity, hold, StopReason.INTERRUPTED.

    SafetyWatch(monitor, session, settings, seq, output, log, on_fresh_again)
      .check(now, age_s, fresh) -> True when the period ends here (nothing more is commanded)
"""

from __future__ import annotations

import math

import numpy as np

from offboard.flight.navigation import NavigationWatch
from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase

COMMANDING = (Phase.ENGAGE, Phase.ARM, Phase.CLIMB, Phase.TRACK, Phase.HOLD)  # stale telemetry is warned about
ENGAGED = (Phase.ARM, Phase.TAKEOFF, Phase.CLIMB, Phase.TRACK)  # a takeover or the stale limit ends these


class SafetyWatch:
    def __init__(self, monitor, session, settings, seq, output, log, on_fresh_again=None):
        self.monitor = monitor
        self.session = session
        self.s = settings
        self.seq = seq
        self.output = output
        self.log = log
        self._on_fresh_again = on_fresh_again or (lambda: None)
        self.stale_since: float | None = None  # clock time telemetry went stale
        self.stop_requested = False
        self.nav = NavigationWatch(session, settings.max_position_error_m, log)

    def request_stop(self) -> None:
        self.stop_requested = True

    def check(self, now_s: float, age_s: float, fresh: bool) -> bool:
        seq = self.seq
        self._watch_staleness(fresh, age_s, now_s)
        if self.session.heartbeat_age_s(now_s) > self.s.heartbeat_timeout_s:
            self._link_lost(now_s)
            return True
        if self._taken_over():
            return True
        if seq.phase in ENGAGED and not self.stop_requested:
            why = self.nav.check(now_s)
            if why is not None:
                seq.stop(StopReason.NAVIGATION_LOST, why, hold=True)
                return seq.phase is Phase.DONE
        if self.stop_requested and seq.phase not in (Phase.HOLD, Phase.DONE):
            self.log("stop requested: zero velocity, then hold")
            seq.stop(StopReason.INTERRUPTED, "interrupted by signal", hold=True)
            if seq.phase is Phase.DONE:
                return True
        return False

    def _watch_staleness(self, fresh: bool, age_s: float, now_s: float) -> None:
        phase = self.seq.phase
        if not fresh and self.stale_since is None and phase in COMMANDING:
            self.stale_since = now_s
            shown = "none yet" if not math.isfinite(age_s) else f"{age_s:.2f} s old"
            self.log(f"warning: telemetry stale ({shown}, limit {self.s.stale_after_s:g} s): commanding zero velocity")
        elif fresh and self.stale_since is not None:
            self.log(f"telemetry fresh again after {now_s - self.stale_since:.2f} s: resuming")
            self.stale_since = None
            self._on_fresh_again()
        if phase in ENGAGED:
            hb = self.session.heartbeat
            verdict = self.monitor.stale_verdict(self.stale_since, now_s, hb.t_s if hb is not None else math.inf)
            if verdict is not None:
                self.seq.stop(StopReason.SAFETY_STOP, verdict, hold=True)

    def _link_lost(self, now_s: float) -> None:
        ses = self.session
        hb_age = ses.heartbeat_age_s(now_s)
        if self.seq.phase is not Phase.DONE and ses.target_system is not None and self.output.touched:
            try:  # best effort: if only the downlink died, the vehicle still hears these
                self.output.send(np.zeros(4), ses.vehicle_state())
                ses.set_mode(self.seq.handback.mode)
            except Exception:  # noqa: BLE001 - the link is already gone; nothing more to do
                pass
        message = (
            f"vehicle heartbeat lost: nothing from {ses.target_system}/"
            f"{ses.target_component} on {ses.url} for {hb_age:.1f} s "
            f"(limit {self.s.heartbeat_timeout_s:g} s)"
            + ("; the vehicle closed the connection" if getattr(ses.connection, "peer_closed", False) else "")
            + "; stopped commanding"
        )
        self.seq.end(StopReason.LINK_LOST, message, level="error: ")

    def _taken_over(self) -> bool:
        seq = self.seq
        if seq.phase not in ENGAGED or not seq.engaged:
            return False
        ses = self.session
        why = self.monitor.takeover_verdict(ses.mode, ses.autopilot.tracking_mode, ses.armed, seq.armed_seen)
        if why is None:
            return False
        seq.end(StopReason.PILOT_TAKEOVER, f"{why}: pilot or failsafe took over; the companion stopped commanding")
        return True
