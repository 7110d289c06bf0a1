"""Scalar time signals with analytic derivatives: the building blocks of references
and disturbances. All accept a float or a numpy array of times (s)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sine:
    """amplitude * sin(freq_rad_s * t + phase_rad)."""

    amplitude: float
    freq_rad_s: float
    phase_rad: float = 0.0

    def derivative(self, t, order: int = 0):
        w = self.freq_rad_s
        # d^n/dt^n sin(wt + p) = w^n sin(wt + p + n pi/2)
        return self.amplitude * w**order * np.sin(w * np.asarray(t, float) + self.phase_rad + order * np.pi / 2)


@dataclass(frozen=True)
class SineSum:
    """offset + sum of sines; its derivatives of any order are exact."""

    offset: float
    terms: tuple[Sine, ...] = ()

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        out = np.full(t.shape, self.offset if order == 0 else 0.0)
        for term in self.terms:
            out = out + term.derivative(t, order)
        return out


@dataclass(frozen=True)
class MinJerkPath:
    """Quintic minimum-jerk segments through knots, at rest at every knot.

    knots_s must increase; values has one entry per knot. Before the first knot and
    after the last the signal holds its end value."""

    knots_s: tuple[float, ...]
    values: tuple[float, ...]

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        knots = np.asarray(self.knots_s)
        vals = np.asarray(self.values)
        if len(knots) == 1:
            return np.full(t.shape, vals[0] if order == 0 else 0.0)
        idx = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        t0, t1 = knots[idx], knots[idx + 1]
        duration = t1 - t0
        s = np.clip((t - t0) / duration, 0.0, 1.0)
        delta = vals[idx + 1] - vals[idx]
        # blend(s) = 10 s^3 - 15 s^4 + 6 s^5 and its derivatives in s
        polys = (
            10 * s**3 - 15 * s**4 + 6 * s**5,
            30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3,
            60 - 360 * s + 360 * s**2,
        )
        if order == 0:
            return vals[idx] + delta * polys[0]
        inside = (t >= knots[0]) & (t <= knots[-1])
        return np.where(inside, delta * polys[order] / duration**order, 0.0)


@dataclass(frozen=True)
class Piecewise:
    """values[i] on [breaks[i-1], breaks[i]); values has len(breaks) + 1 entries."""

    breaks_s: tuple[float, ...]
    values: tuple[float, ...]

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        if order:
            return np.zeros(t.shape)
        return np.asarray(self.values)[np.searchsorted(np.asarray(self.breaks_s), t, side="right")]


@dataclass(frozen=True)
class SignOf:
    """amplitude * sign(inner(t)), as the paper's yaw disturbance (eq. 41)."""

    amplitude: float
    inner: SineSum

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        if order:
            return np.zeros(t.shape)
        return self.amplitude * np.sign(self.inner.derivative(t))
