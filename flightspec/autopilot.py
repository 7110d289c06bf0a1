"""How a real autopilot's velocity loop answers a velocity command (truth side).

The paper's model has no place for it; a real autopilot (ArduPilot) shows per-axis dead
time, a first-order lag, and acceleration/jerk limits. Both simulated plants (the
in-process one of `offboard experiment` and `sitl_plant`) use this one model, so a
flight in either sees the same vehicle. Axes: [forward, lateral, vertical, yaw].
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ResponseSpec:
    dead_time_s: tuple[float, ...] = (0.0,) * 4
    lag_s: tuple[float, ...] = (0.0,) * 4  # first-order time constant on the command
    accel_max: tuple[float, ...] = (np.inf,) * 4  # m/s^2, rad/s^2
    jerk_max: tuple[float, ...] = (np.inf,) * 4  # m/s^3, rad/s^3

    @property
    def active(self) -> bool:
        return (
            any(self.dead_time_s)
            or any(self.lag_s)
            or np.isfinite(self.accel_max).any()
            or np.isfinite(self.jerk_max).any()
        )

    @property
    def shapes_acceleration(self) -> bool:
        return bool(np.isfinite(self.accel_max).any() or np.isfinite(self.jerk_max).any())

    def scaled_delay(self, factor: float) -> ResponseSpec:
        return ResponseSpec(tuple(d * factor for d in self.dead_time_s), self.lag_s, self.accel_max, self.jerk_max)


class VelocityLoop:
    """Stateful: commands go in with their send time; the effective command and the shaped
    acceleration come out. Time is the simulation's (s)."""

    def __init__(self, spec: ResponseSpec):
        self.spec = spec
        self._dead = np.asarray(spec.dead_time_s, float)
        self._lag = np.asarray(spec.lag_s, float)
        self._a_max = np.asarray(spec.accel_max, float)
        self._j_max = np.asarray(spec.jerk_max, float)
        self.reset()

    def reset(self, mu0=None, accel0=None) -> None:
        self._history: collections.deque = collections.deque()  # (t_sent, mu)
        self._initial = np.zeros(4) if mu0 is None else np.asarray(mu0, float).copy()
        self.mu_lagged = self._initial.copy()
        self.accel = np.zeros(4) if accel0 is None else np.asarray(accel0, float).copy()

    def push(self, t: float, mu) -> None:
        self._history.append((float(t), np.asarray(mu, float).copy()))
        horizon = float(self._dead.max()) + 1.0
        while len(self._history) > 2 and self._history[1][0] < t - horizon:
            self._initial = self._history.popleft()[1]

    def delayed(self, t: float) -> np.ndarray:
        """Per axis, the newest command sent at or before t - dead_time (zero-order hold)."""
        out = self._initial.copy()
        for axis in range(4):
            cutoff = t - self._dead[axis] + 1e-9
            for t_sent, mu in reversed(self._history):
                if t_sent <= cutoff:
                    out[axis] = mu[axis]
                    break
        return out

    def effective(self, t: float, h: float) -> np.ndarray:
        """Advance the lag by h and return the command the dynamics see at t."""
        target = self.delayed(t)
        lagging = self._lag > 0
        alpha = np.where(lagging, 1.0 - np.exp(-h / np.where(lagging, self._lag, 1.0)), 1.0)
        self.mu_lagged = self.mu_lagged + alpha * (target - self.mu_lagged)
        return self.mu_lagged.copy()

    def shape(self, accel_desired: np.ndarray, h: float) -> np.ndarray:
        """Jerk-limit the acceleration toward the desired one, then clip it."""
        step = np.clip(accel_desired - self.accel, -self._j_max * h, self._j_max * h)
        self.accel = np.clip(self.accel + step, -self._a_max, self._a_max)
        return self.accel.copy()
