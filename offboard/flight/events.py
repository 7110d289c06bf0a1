"""The flight's event log: every line timestamped on the loop clock, kept for the result and
passed to the caller's log function (whose failure, a closed stdout, never ends a flight).

    log = EventLog(clock, print)
    log(text)                  shown and kept (an EventLog is the log function the parts are handed)
    log.event(text)            kept only (phase changes)
    log.progress(now, text)    shown at most every 2 s
"""

from __future__ import annotations


class EventLog:
    def __init__(self, clock, log=None):
        self.clock = clock
        self.events: list[str] = []
        self._log_fn = log or (lambda text: None)
        self._next_progress_s = 0.0

    def log(self, text: str) -> None:
        """An event that is also shown."""
        self.event(text)
        try:
            self._log_fn(text)
        except Exception:  # noqa: BLE001 - a closed stdout must not end the flight; the event is kept
            pass

    __call__ = log

    def event(self, text: str) -> None:
        """An event kept for the result only."""
        self.events.append(f"{self.clock.now():9.3f} {text}")

    def progress(self, now_s: float, text: str) -> None:
        """A progress line at most every 2 s (waiting phases, the climb)."""
        if now_s >= self._next_progress_s:
            self._next_progress_s = now_s + 2.0
            self.log(text)

    def progress_from(self, t_s: float) -> None:
        """The next progress line not before clock time t_s."""
        self._next_progress_s = t_s
