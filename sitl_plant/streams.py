"""Per-link message rate scheduler (simulation time; no I/O).

Each stream has an interval; a stream (re)started at t is due at once, then on the grid
k x interval of simulation time (k an integer, counted from t = 0). `due(now)` returns the
streams whose time has come and books each one's next slot on that grid, so the long-run rate
is exact even when the loop wakes late; a loop that fell more than one interval behind skips
ahead instead of bursting. On one grid, streams whose periods divide one another fall due at
the same instants (a 10 Hz slot is every fifth 50 Hz one) and share the loop's wake-ups.
"""

from __future__ import annotations

import math

GRID_TOL_S = 1e-6  # slots this close count as the same instant (k x interval is rounded per stream)


class RateScheduler:
    def __init__(self, rates_hz: dict[int, float], start_s: float = 0.0):
        self.default_hz = dict(rates_hz)
        self._interval: dict[int, float] = {}
        self._slot: dict[int, int] = {}  # k of the last slot booked
        self._next: dict[int, float] = {}
        for msg_id, hz in rates_hz.items():
            self.set_rate(msg_id, hz, start_s)

    def set_rate(self, msg_id: int, hz: float, now: float) -> None:
        """hz <= 0 stops the stream; otherwise it is due at once, then on its grid."""
        if hz <= 0 or not math.isfinite(hz):
            self._interval.pop(msg_id, None)
            self._slot.pop(msg_id, None)
            self._next.pop(msg_id, None)
            return
        interval = 1.0 / hz
        self._interval[msg_id] = interval
        self._slot[msg_id] = math.floor(now / interval)
        self._next[msg_id] = now

    def set_interval_us(self, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stop, 0 default, > 0 interval."""
        if not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            self.set_rate(msg_id, self.default_hz.get(msg_id, 0.0), now)
        elif interval_us < 0:
            self.set_rate(msg_id, 0.0, now)
        else:
            self.set_rate(msg_id, 1e6 / interval_us, now)
        return True

    def rate_hz(self, msg_id: int) -> float:
        iv = self._interval.get(msg_id)
        return 0.0 if iv is None else 1.0 / iv

    def due(self, now: float) -> list[int]:
        out = []
        for msg_id, nxt in self._next.items():
            if now >= nxt - GRID_TOL_S:
                out.append(msg_id)
                iv = self._interval[msg_id]
                k = self._slot[msg_id] + 1
                if k * iv <= now - iv:  # more than one interval behind: skip ahead
                    k = math.floor(now / iv) + 1
                self._slot[msg_id] = k
                self._next[msg_id] = k * iv
        return out

    def next_due(self) -> float:
        return min(self._next.values(), default=math.inf)
