"""The navigation-health check of every engaged period (the verdict itself: offboard/link/health.py).

    NavigationWatch(session, max_error_m, log)
      .check(now) -> a stop message when the autopilot's position may no longer be flown on, else None
      .summary()  -> results.json's "navigation": the verdict, when trust was lost and how late we saw it

An unknown verdict (the autopilot sends no estimator report, or it stopped) is warned about once,
after `grace_s` in flight, and the flight goes on: the reports are not sent by every autopilot.
"""

from __future__ import annotations

from offboard.link import codec
from offboard.link.health import HEALTH_STREAMS, navigation_verdict


class NavigationWatch:
    def __init__(self, session, max_error_m: float, log, grace_s: float = 3.0):
        self.session = session
        self.max_error_m = max_error_m
        self.log = log
        self.grace_s = grace_s
        self._since: float | None = None  # first engaged check
        self._warned_unknown = False
        self.lost: dict | None = None  # when and why trust was lost
        self.last_why = ""
        self._last_now: float | None = None

    def check(self, now_s: float) -> str | None:
        if self._since is None:
            self._since = now_s
        self._last_now = now_s
        verdict = navigation_verdict(self.session.autopilot, self.session.vehicle.nav, now_s, self.max_error_m)
        self.last_why = verdict.why
        if verdict.unknown:
            if not self._warned_unknown and now_s - self._since >= self.grace_s:
                self._warned_unknown = True
                self.log(f"warning: navigation health unknown: {verdict.why}; flying on the position alone")
            return None
        if verdict.trusted:
            if self._warned_unknown:
                self._warned_unknown = False
                self.log(f"navigation health known again: {verdict.why}")
            return None
        late_s = now_s - verdict.flagged_t_s if verdict.flagged_t_s is not None else None
        self.lost = {"why": verdict.why, "seen_s_after_report": None if late_s is None else round(late_s, 3)}
        after = "" if late_s is None else f" ({late_s:.3f} s after the report)"
        return f"navigation: {verdict.why}{after}; stopping"

    def summary(self) -> dict:
        """-> the limit, the last verdict, the loss (or None) and each report's rate over its last 2 s."""
        rates = {}
        ses, now = self.session, self._last_now
        if now is not None and ses.autopilot is not None and hasattr(ses, "arrival_rate_hz"):
            for msg_id in HEALTH_STREAMS.get(ses.autopilot, ()):
                rates[codec.message_name(msg_id)] = round(ses.arrival_rate_hz(msg_id, now, 2.0), 1)
        return {"max_position_error_m": self.max_error_m, "last": self.last_why, "lost": self.lost, "reports_hz": rates}
