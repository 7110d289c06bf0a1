"""The disturbance d(t) as the RK4 steps ask for it: evaluated ahead in one vectorised call.

A scenario's disturbance is cheap per call in bulk and dear one at a time, and each physics
step asks for it at three times (t, t + h/2, t + h). `prefetch` evaluates every time the next
steps will ask for, at least PREFETCH_S of simulation time, and keeps them until the steps run
past them or the disturbance clock's origin moves. The times are computed with the same float
operations as the loop's stepping and rk4_step, so the lookups hit exactly; a time that was not
foreseen is evaluated alone (the same value: d is a function of t alone).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl_plant.physics import Vec4

PREFETCH_S = 0.25  # simulation time of d(t) evaluated per vectorised call


class DisturbanceCache:
    def __init__(self, disturbance: Callable[[float], Vec4]):
        self.disturbance = disturbance
        self._values: dict[float, Vec4] = {}
        self._origin: float | None = None  # the clock origin and the end (t_phys) of what prefetch evaluated
        self._until = -math.inf

    def value(self, t: float) -> Vec4:
        """d(t): the prefetched value, else evaluated now."""
        d = self._values.get(t)
        if d is None:
            d = self._values[t] = tuple(float(v) for v in self.disturbance(t))  # type: ignore[assignment]
        return d  # type: ignore[return-value]

    def prefetch(
        self, batch: Callable[[list], object] | None, t0: float | None, t_phys: float, h: float, n_steps: int
    ) -> None:
        """Evaluate d at every time the next n_steps (>= PREFETCH_S) steps of h from t_phys ask for.

        t0: t_phys at which the disturbance clock reads 0 (None: not started, nothing to do);
        batch: the vectorised d (times -> rows), None to evaluate one time at a time."""
        if batch is None or n_steps <= 0:
            return
        if t0 is None:
            return
        if t0 == self._origin and t_phys + n_steps * h < self._until:
            return
        times = []
        tp = t_phys
        for _ in range(max(n_steps, int(PREFETCH_S / h))):
            t = tp - t0
            times.extend((t, t + h / 2, t + h))
            tp += h
        values = batch(times)
        rows = values.tolist() if hasattr(values, "tolist") else values
        self._values = {t: tuple(row) for t, row in zip(times, rows)}
        self._origin, self._until = t0, tp
