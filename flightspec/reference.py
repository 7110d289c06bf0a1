"""Reference trajectories eta_d(t) = [x, y, z, psi] (inertial frame, z up, psi CCW from x)
with their first and second time derivatives, evaluated analytically."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

_MIN_SPEED_M_S = 1e-3  # below this the path tangent is undefined; yaw rate is taken as zero


class AxisSignal(Protocol):
    def derivative(self, t, order: int = 0): ...


def _derivatives(signal, t, count: int) -> list:
    if hasattr(signal, "derivatives"):
        return signal.derivatives(t, count)
    return [signal.derivative(t, k) for k in range(count)]


@dataclass(frozen=True)
class TangentYaw:
    """psi_d = atan2(y_d', x_d'), as the paper's Table 2; `offset_rad` turns the nose."""

    offset_rad: float = 0.0


@dataclass(frozen=True)
class RefSample:
    """eta_d and its derivatives; each array has shape (n, 4) (or (4,) for a scalar t)."""

    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


@dataclass(frozen=True)
class Reference:
    x: AxisSignal
    y: AxisSignal
    z: AxisSignal
    yaw: AxisSignal | TangentYaw

    def sample(self, t) -> RefSample:
        t_arr = np.atleast_1d(np.asarray(t, float))
        tangent = isinstance(self.yaw, TangentYaw)
        pos = [
            _derivatives(axis, t_arr, 4 if tangent and i < 2 else 3) for i, axis in enumerate((self.x, self.y, self.z))
        ]
        yaw = self._tangent_yaw(pos[0], pos[1]) if tangent else _derivatives(self.yaw, t_arr, 3)
        eta, eta_dot, eta_ddot = (np.stack([pos[0][k], pos[1][k], pos[2][k], yaw[k]], axis=-1) for k in range(3))
        eta[:, 3] = np.arctan2(np.sin(eta[:, 3]), np.cos(eta[:, 3]))
        if np.ndim(t) == 0:
            return RefSample(eta[0], eta_dot[0], eta_ddot[0])
        return RefSample(eta, eta_dot, eta_ddot)

    def _tangent_yaw(self, x_derivs, y_derivs):
        _, dx, ddx, dddx = x_derivs
        _, dy, ddy, dddy = y_derivs
        speed2 = dx * dx + dy * dy
        moving = speed2 > _MIN_SPEED_M_S**2
        safe2 = np.where(moving, speed2, 1.0)
        psi = np.arctan2(dy, dx) + self.yaw.offset_rad
        cross = dx * ddy - dy * ddx  # psi' = cross / |v|^2
        psi_dot = np.where(moving, cross / safe2, 0.0)
        cross_dot = dx * dddy - dy * dddx
        speed2_dot = 2.0 * (dx * ddx + dy * ddy)
        psi_ddot = np.where(moving, (cross_dot * safe2 - cross * speed2_dot) / safe2**2, 0.0)
        return psi, psi_dot, psi_ddot


@dataclass(frozen=True)
class ClampedCubicSpline:
    """C2 cubic spline through knots (t_i, v_i), at rest at both ends (v' = 0 at t_0 and t_n).

    Position, velocity and acceleration are continuous everywhere (jerk is piecewise
    constant), so the NMPC's feed-forward eta_d', eta_d'' has no jumps. Outside
    [t_0, t_n] the signal holds its end value with zero derivatives. Built by
    `ClampedCubicSpline.through(knots_s, values)`; the per-segment coefficients are
    v(t) = a + b s + c s^2 + d s^3 with s = t - t_i."""

    knots_s: tuple[float, ...]
    coeffs: tuple[tuple[float, float, float, float], ...]  # (a, b, c, d) per segment

    @classmethod
    def through(cls, knots_s, values) -> ClampedCubicSpline:
        t = np.asarray(knots_s, float)
        v = np.asarray(values, float)
        if t.ndim != 1 or t.shape != v.shape or len(t) < 2:
            raise ValueError("need matching 1-D knots and values, at least 2 of each")
        h = np.diff(t)
        if np.any(h <= 0) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("knots must be finite and strictly increasing, values finite")
        n = len(t)
        # second derivatives M_i from the clamped end conditions (tridiagonal, Thomas algorithm)
        slope = np.diff(v) / h
        diag = np.empty(n)
        rhs = np.empty(n)
        diag[0], rhs[0] = 2 * h[0], 6 * slope[0]  # v'(t_0) = 0
        diag[-1], rhs[-1] = 2 * h[-1], -6 * slope[-1]  # v'(t_n) = 0
        diag[1:-1] = 2 * (h[:-1] + h[1:])
        rhs[1:-1] = 6 * (slope[1:] - slope[:-1])
        upper = np.concatenate([h, [0.0]])  # upper[i] couples row i to i+1
        lower = np.concatenate([[0.0], h])  # lower[i] couples row i to i-1
        for i in range(1, n):
            w = lower[i] / diag[i - 1]
            diag[i] -= w * upper[i - 1]
            rhs[i] -= w * rhs[i - 1]
        m = np.empty(n)
        m[-1] = rhs[-1] / diag[-1]
        for i in range(n - 2, -1, -1):
            m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i]
        a = v[:-1]
        b = slope - h * (2 * m[:-1] + m[1:]) / 6
        c = m[:-1] / 2
        d = (m[1:] - m[:-1]) / (6 * h)
        return cls(tuple(float(x) for x in t), tuple(zip(*(map(float, col) for col in (a, b, c, d)))))

    def derivative(self, t, order: int = 0):
        t = np.asarray(t, float)
        knots = np.asarray(self.knots_s)
        co = np.asarray(self.coeffs)
        idx = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(co) - 1)
        inside = (t >= knots[0]) & (t <= knots[-1])
        s = np.clip(t, knots[0], knots[-1]) - knots[idx]
        a, b, c, d = co[idx, 0], co[idx, 1], co[idx, 2], co[idx, 3]
        if order == 0:
            return a + s * (b + s * (c + s * d))
        if order == 1:
            out = b + s * (2 * c + 3 * s * d)
        elif order == 2:
            out = 2 * c + 6 * s * d
        elif order == 3:
            out = 6 * d
        else:
            out = np.zeros(t.shape)
        return np.where(inside, out, 0.0)
