"""Gaps in our own loop: periods in which the companion did not run (a stalled process, a long
garbage-collection pause, an overloaded host), seen on the loop's monotonic clock.

    GapWatch(session, settings, seq, output, log, on_resume)
      .stalled_in_period(now)  the running period stalled: its setpoint is not sent (Output.held_back)
      .begin(now)         at a period's start, before the socket is read: a gap is logged and counted
      .drained(now)       after the period's read: everything read so far may predate the gap's end
      .check(now) -> True when the period ends here (nothing is commanded)
      .report() -> dict   the `gaps` block of results.json

No period for longer than GAP_S is a gap: "no control period for 3.02 s (process stalled?)".
While we were away the autopilot may have failed over (PX4: COM_OF_LOSS_T, 1 s by default, then
RTL; ArduPilot: GUID_TIMEOUT, 3 s), and the heartbeats that said so may still wait in the socket
behind older ones, or be lost. So after a gap of `gap_unsure_s` or longer nothing more is sent
until the vehicle's mode is known from a HEARTBEAT or CURRENT_MODE received after the drain
(asked for at once with REQUEST_MESSAGE; the 1 Hz heartbeat otherwise). If it left OFFBOARD/GUIDED
(or, in the hand-back, the hold we asked for) the flight ends there, StopReason.PILOT_TAKEOVER,
saying which mode and for how long we were away, and nothing more is commanded: no setpoint (on
PX4 a setpoint stream coming back clears the offboard-loss failsafe and returns to OFFBOARD) and
no mode request. Without a fresh heartbeat within the heartbeat timeout: StopReason.LINK_LOST,
nothing sent. A shorter gap keeps streaming; the next fresh heartbeat is still checked (and the
periodic takeover check acts on it).
"""

from __future__ import annotations

from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase
from offboard.flight.watch import ENGAGED
from offboard.link import codec
from offboard.link.autopilot import Autopilot

GAP_S = 0.15  # no period for longer than this is a gap (4-5 periods at 30 Hz)
MSG_ID_HEARTBEAT = 0
_MAX_DRAIN_READS = 20  # full reads in a row after a gap before the drain is taken as done


class GapWatch:
    def __init__(self, session, settings, seq, output, log, on_resume=None):
        self.session = session
        self.s = settings
        self.seq = seq
        self.output = output
        self.log = log
        self._on_resume = on_resume or (lambda: None)
        self.gaps: list[dict] = []
        self._last_start: float | None = None
        self._open: dict | None = None  # the gap whose aftermath is not settled yet
        self._drained_at: float | None = None
        self._end_s = 0.0

    @property
    def unsure(self) -> bool:
        """After a long gap, until a fresh mode is known: nothing may be sent."""
        return self._open is not None and self._open["held"]

    def stalled_in_period(self, now_s: float) -> bool:
        """The running period itself stalled (its start is `gap_unsure_s` or more ago): what it computed
        must not leave; the next period's begin() sees the gap."""
        return self._last_start is not None and now_s - self._last_start >= self.s.gap_unsure_s

    def begin(self, now_s: float) -> None:
        last, self._last_start = self._last_start, now_s
        if last is None or now_s - last <= max(GAP_S, 2.0 * self.s.period_s):
            return
        away = now_s - last
        held = away >= self.s.gap_unsure_s and self.seq.phase is not Phase.DONE
        gap = dict(t_s=round(last, 3), duration_s=round(away, 3), phase=self.seq.phase.value, held=held)
        self.gaps.append(gap)
        then = (
            f": nothing sent until a heartbeat read after it shows the mode (>= {self.s.gap_unsure_s:g} s: "
            "the autopilot may have failed over)"
            if held
            else ": streaming on, checking the next heartbeat"
        )
        self.log(f"warning: no control period for {away:.2f} s (process stalled?){then}")
        self._open, self._drained_at, self._end_s = gap, None, now_s

    def drained(self, now_s: float, read: int = 0) -> None:
        gap = self._open
        if gap is None or self._drained_at is not None:
            return
        limit = getattr(self.session.connection, "max_drain", None)
        for _ in range(_MAX_DRAIN_READS):  # a read that came back full left more behind: read on
            if limit is None or (read or 0) < limit:
                break
            read = self.session.update()
        self._drained_at = now_s = max(now_s, self.session.clock.now())
        state = self.session.vehicle_state()
        if state is not None:
            gap["first_state_age_s"] = round(state.age_s(now_s), 3)
            gap["first_state_timed_by"] = "autopilot" if state.stamped else "arrival"
        if gap["held"] and self.session.target_system is not None:
            # ask for the mode now rather than wait for the 1 Hz heartbeat (asking is no command)
            self.session.request_message(MSG_ID_HEARTBEAT)
            if self.session.autopilot is Autopilot.PX4:
                self.session.request_message(codec.MSG_ID_CURRENT_MODE)

    def check(self, now_s: float) -> bool:
        gap = self._open
        if gap is None or self._drained_at is None:
            return False
        seen = self.session.vehicle.heard_since(self._drained_at)
        if seen is None:
            if not gap["held"]:
                return False
            waited = now_s - self._end_s
            if waited > self.s.heartbeat_timeout_s:
                gap["outcome"] = "no heartbeat"
                self._open = None
                self.seq.end(
                    StopReason.LINK_LOST,
                    f"no vehicle heartbeat for {waited:.1f} s after a gap of {gap['duration_s']:.2f} s in the "
                    "companion's loop: the vehicle's mode is unknown; stopped commanding (nothing sent since the gap)",
                    level="error: ",
                )
                return True
            return True
        mode, source, t_seen = seen
        self._open = None
        gap.update(mode_after=mode, mode_from=source, mode_known_after_s=round(t_seen - self._end_s, 3))
        ours = {self.session.autopilot.tracking_mode}
        if self.seq.phase is Phase.HOLD:
            ours.add(self.seq.handback.mode)
        if self.seq.engaged and self.seq.phase in (*ENGAGED, Phase.HOLD) and mode not in ours:
            gap["outcome"] = "vehicle left our mode"
            again = " (--takeover does not re-engage after a gap)" if self.s.takeover else ""
            self.seq.end(
                StopReason.PILOT_TAKEOVER,
                f"vehicle left {self.session.autopilot.tracking_mode} while the companion was not running: "
                f"now {mode} ({source} {t_seen - self._end_s:.2f} s after resuming), after a gap of "
                f"{gap['duration_s']:.2f} s; the companion stopped commanding and will not re-enter{again}",
                level="stopping: ",
            )
            return True
        gap["outcome"] = "flew on"
        self.log(
            f"after the {gap['duration_s']:.2f} s gap the vehicle is in {mode} ({source} "
            f"{t_seen - self._end_s:.2f} s after resuming): flying on"
        )
        if gap["held"]:
            self._on_resume()
        return False

    def report(self) -> dict:
        state = self.session.vehicle_state()
        timed_by = (
            "autopilot time_boot_ms via TIMESYNC"
            if state is not None and state.stamped
            else "arrival time (no TIMESYNC mapping)"
        )
        return dict(
            count=len(self.gaps),
            longest_s=max((g["duration_s"] for g in self.gaps), default=0.0),
            threshold_s=GAP_S,
            unsure_threshold_s=self.s.gap_unsure_s,
            state_timed_by=timed_by,
            gaps=list(self.gaps),
        )
