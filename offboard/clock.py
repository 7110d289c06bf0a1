"""Clocks the loop is handed: seconds on a monotonic time base, optionally sped up.

With speedup S (the SITL plant run with --speedup S), `now()` advances S seconds per
wall second, so every period and timeout stated in seconds scales together."""

from __future__ import annotations

import time


class MonotonicClock:
    def __init__(self, speedup: float = 1.0):
        if not speedup > 0:
            raise ValueError("speedup must be positive")
        self.speedup = float(speedup)
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speedup

    def sleep_until(self, t: float) -> None:
        wait = (t - self.now()) / self.speedup
        if wait > 0:
            time.sleep(wait)


class FakeClock:
    """For tests: time moves only when slept on or advanced."""

    speedup = 1.0

    def __init__(self, t: float = 0.0):
        self.t = float(t)

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, float(t))

    def advance(self, dt: float) -> None:
        self.t += dt
