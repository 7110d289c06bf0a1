"""The disturbance a simulated vehicle applied, heard over Zenoh, for a flight report.

    sitl/<vehicle_id>/disturbance  {"d": [...], "t_dist_s": t or null, ...}   (sitl-plant --zenoh)

`sitl-plant` publishes the d it applies with the time of its disturbance clock. On the scenario
clock (its default) that is the companion's scenario time, so `at(t)` gives the applied d at the
report's t and the report can plot applied against estimated disturbance. Nothing is heard from
a real vehicle: `at` then returns None and the report keeps d_true unknown (NaN).

The zenoh callback only appends under a lock; `at` is a bisection, cheap enough for the 30 Hz loop.
"""

from __future__ import annotations

import bisect
import threading

from offboard.telemetry import schema

MAX_SAMPLES = 200_000  # ~1.8 h at the plant's 30 Hz truth rate
MAX_GAP_S = 0.5  # older than this before t: the vehicle stopped telling, d unknown


class AppliedDisturbance:
    """Samples (t_dist_s, d) of one vehicle's applied disturbance, in arrival order."""

    def __init__(self, vehicle_id: str, prefix: str = schema.TRUTH_PREFIX):
        self.key = schema.key(schema.check_prefix(prefix), schema.check_vehicle_id(vehicle_id), "disturbance")
        self._t: list[float] = []
        self._d: list[list[float]] = []
        self._lock = threading.Lock()
        self._sub = None
        self.bad = 0

    def start(self, session) -> AppliedDisturbance:
        self._sub = session.declare_subscriber(self.key, self._on_sample)
        return self

    def stop(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
            self._sub = None

    def _on_sample(self, sample) -> None:
        try:
            self.add(schema.loads(sample.payload.to_bytes()))
        except (schema.SchemaError, AttributeError):
            self.bad += 1

    def add(self, payload: dict) -> None:
        """One sitl/<id>/disturbance payload; samples before the clock started (t_dist_s null) are skipped."""
        t, d = payload.get("t_dist_s"), payload.get("d")
        if t is None or not isinstance(d, list) or len(d) != 4:
            return
        row = [float("nan") if v is None else float(v) for v in d]
        with self._lock:
            if self._t and t < self._t[-1]:  # the clock restarted (a new flight): keep the new one
                self._t, self._d = [], []
            if len(self._t) < MAX_SAMPLES:
                self._t.append(float(t))
                self._d.append(row)

    def __len__(self) -> int:
        return len(self._t)

    def at(self, t: float) -> list[float] | None:
        """The applied d of the newest sample at or before t (None if there is none close enough)."""
        with self._lock:
            i = bisect.bisect_right(self._t, t) - 1
            if i < 0 or t - self._t[i] > MAX_GAP_S:
                return None
            return list(self._d[i])
