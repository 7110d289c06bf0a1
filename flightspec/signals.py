"""Scalar time signals with analytic derivatives: the building blocks of references
and disturbances. All accept a float or a numpy array of times (s)."""

from __future__ import annotations

import math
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

    def derivatives(self, t, count: int) -> list:
        """Orders 0..count-1 at once: one sin and one cos per term (the reference's hot path)."""
        t = np.asarray(t, float)
        out = [np.full(t.shape, self.offset)] + [np.zeros(t.shape) for _ in range(count - 1)]
        for term in self.terms:
            w = term.freq_rad_s
            phase = w * t + term.phase_rad
            s, c = term.amplitude * np.sin(phase), term.amplitude * np.cos(phase)
            cycle = (s, c, -s, -c)  # d^n/dt^n sin = sin(. + n pi/2)
            for k in range(count):
                out[k] = out[k] + w**k * cycle[k % 4]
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


def _smoothstep(s, order: int):
    """Quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5 on s in [0, 1] (0 below, 1 above) and its
    derivatives in s; flat to second order at both ends."""
    inside = (s > 0.0) & (s < 1.0)
    c = np.clip(s, 0.0, 1.0)
    polys = (
        10 * c**3 - 15 * c**4 + 6 * c**5,
        30 * c**2 - 60 * c**3 + 30 * c**4,
        60 * c - 180 * c**2 + 120 * c**3,
        60 - 360 * c + 360 * c**2,
    )
    return polys[0] if order == 0 else np.where(inside, polys[order], 0.0)


@dataclass(frozen=True)
class Tapered:
    """offset + window(t) * (inner(t) - inner.offset): the oscillation fades in over
    [0, ramp_s] and out over [end_s - ramp_s, end_s] (quintic smoothstep), so the signal
    starts and ends at `offset` at rest. Derivatives up to order 3 by Leibniz' rule."""

    inner: SineSum
    ramp_s: float
    end_s: float

    def _window(self, t, order: int):
        # w(t) = up(t / ramp) * up((end - t) / ramp); d/dt of the second factor flips sign
        r = self.ramp_s
        up = [_smoothstep(t / r, k) / r**k for k in range(order + 1)]
        down = [(-1) ** k * _smoothstep((self.end_s - t) / r, k) / r**k for k in range(order + 1)]
        return sum(math.comb(order, k) * up[k] * down[order - k] for k in range(order + 1))

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        osc = SineSum(0.0, self.inner.terms)
        out = sum(math.comb(order, k) * self._window(t, k) * osc.derivative(t, order - k) for k in range(order + 1))
        return out + (self.inner.offset if order == 0 else 0.0)


@dataclass(frozen=True)
class Raised:
    """signal(t) + by: a signal moved by a constant (its derivatives unchanged)."""

    signal: object
    by: float

    def derivative(self, t, order: int = 0):
        out = np.asarray(self.signal.derivative(t, order), float)
        return out + self.by if order == 0 else out


def raised(signal, by: float):
    """signal + by, keeping a SineSum a SineSum (the compiled controller step has its symbolic form)."""
    if isinstance(signal, SineSum):
        return SineSum(signal.offset + by, signal.terms)
    if isinstance(signal, Sine):
        return SineSum(by, (signal,))
    return Raised(signal, by)
