"""Per-period timing and counts of a flight -> the `timing` block of results.json.

The loop calls `record()` once per period; TRACK periods feed the figures (loop work, send time,
telemetry age, compute time, deadline misses), every period feeds the all-phases counts."""

from __future__ import annotations

import math

from offboard.experiment.metrics import percentiles


class FlightStats:
    def __init__(self, rate_hz: float, speedup: float = 1.0):
        self.rate_hz = rate_hz
        self.speedup = speedup
        self.loop_ms: list[float] = []
        self.age_ms: list[float] = []
        self.send_ms: list[float] = []
        self.compute_ms: list[float] = []
        self.misses = self.steps = self.stale_steps = 0
        self.all_misses = self.all_steps = 0

    def record(
        self,
        in_track: bool,
        missed: bool,
        work_ms: float,
        send_ms: float,
        compute_ms: float | None,
        stale: bool,
        sent_age_s: float,
    ) -> None:
        self.all_steps += 1
        self.all_misses += missed
        if not in_track:
            return
        self.steps += 1
        self.misses += missed
        self.stale_steps += stale
        self.loop_ms.append(work_ms)
        self.send_ms.append(send_ms)
        if math.isfinite(sent_age_s):
            self.age_ms.append(sent_age_s * 1e3)
        if compute_ms is not None:
            self.compute_ms.append(compute_ms)

    def timing(self) -> dict:
        loop = percentiles(self.loop_ms)
        age = percentiles(self.age_ms)
        compute = percentiles(self.compute_ms)
        return {
            "loop_ms": {"median": loop["median"], "p99": loop["p99"], "max": loop["max"]},
            "deadline_misses": int(self.misses),
            "deadline_miss_fraction": self.misses / self.steps if self.steps else float("nan"),
            "telemetry_age_ms": {"median": age["median"], "p99": age["p99"], "max": age["max"]},
            "send_ms": {"p99": percentiles(self.send_ms)["p99"]},
            "compute_ms": {"median": compute["median"], "p99": compute["p99"]},
            "track_steps": int(self.steps),
            "stale_steps": int(self.stale_steps),
            "loop_steps_all_phases": int(self.all_steps),
            "deadline_misses_all_phases": int(self.all_misses),
            "rate_hz": self.rate_hz,
            "speedup": float(self.speedup),
        }
