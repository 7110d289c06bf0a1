"""LiveReference: the one reference model behind `offboard run --live` (pure math, no I/O).

A `flightspec.reference.Reference` whose four axis signals are piecewise polynomials that grow
as inputs arrive: the stack samples it like any scenario reference (eta_d, eta_d', eta_d'' in
the controllers' frame, ENU, z up, psi CCW from east), so every controller flies live input.
Each new input starts from the reference's own state at the time it is applied (position,
velocity and acceleration continuous: C2), so the NMPC never sees a step.

Pieces: a goal is one quintic per axis from (p0, v0, a0) to (p1, 0, 0), all axes sharing the
shortest duration that keeps the limits (horizontal speed and acceleration as vector norms);
a goal that cannot be reached in one quintic from a moving state brakes to rest first. A
trajectory is a C2 cubic spline through its timed points, clamped to the present (v0, a0) at
its start and to rest (v = a = 0) at its end by two free knots in the end intervals.
Internally yaw is continuous (unwrapped); the sampled eta_d[3] is wrapped as every Reference's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightspec.reference import Reference, RefSample

_NC = 6  # coefficients per axis per piece (quintic, power basis in s = t - start)
_SAMPLES = 129  # per piece when checking the limits
_SEARCH_MARGIN = 0.995  # the duration search keeps this fraction of each limit (sampling error)
_HISTORY_S = 1.0  # pieces that ended longer ago than this before a new input are dropped
_MAX_POINTS = 2000  # a trajectory's points (the spline solve is dense)
DEFAULT_ACCEL_M_S2 = 1.5  # when the autopilot response gives no finite acceleration limit
DEFAULT_YAW_ACCEL_RAD_S2 = 1.0
JERK_PER_ACCEL_1_S = 4.0  # goals and holds keep |jerk| <= this x the acceleration limit, per axis
DEFAULT_MARGIN = 0.6  # of the controller's command bounds: the NMPC keeps room to correct


class TooFast(ValueError):
    """A trajectory whose spline exceeds the limits; the message says which and where."""


@dataclass(frozen=True)
class LiveLimits:
    """What the reference never exceeds: horizontal speed (vector norm), climb and descent
    rates, acceleration (horizontal norm and vertical), yaw rate and yaw acceleration."""

    speed_m_s: float
    climb_m_s: float
    descent_m_s: float
    accel_m_s2: float
    yaw_rate_rad_s: float
    yaw_accel_rad_s2: float

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"LiveLimits.{name} must be finite and > 0, got {value!r}")

    @classmethod
    def from_vehicle(cls, vehicle, mu_max, margin: float = DEFAULT_MARGIN) -> LiveLimits:
        """From the controller's command bounds mu_max (forward, lateral, vertical m/s, yaw rad/s)
        times `margin`, and the vehicle's [autopilot_response] accel_max where finite (times
        `margin`), else the defaults above."""
        mu = np.asarray(mu_max, float)
        acc = np.asarray(vehicle.response.accel_max, float)
        lin = acc[:3][np.isfinite(acc[:3])]
        accel = margin * float(lin.min()) if lin.size else DEFAULT_ACCEL_M_S2
        yaw_acc = margin * float(acc[3]) if np.isfinite(acc[3]) else DEFAULT_YAW_ACCEL_RAD_S2
        return cls(
            speed_m_s=margin * float(min(mu[0], mu[1])),
            climb_m_s=margin * float(mu[2]),
            descent_m_s=margin * float(mu[2]),
            accel_m_s2=accel,
            yaw_rate_rad_s=margin * float(mu[3]),
            yaw_accel_rad_s2=yaw_acc,
        )

    def capped(self, speed_m_s: float | None) -> LiveLimits:
        """These limits with the speeds (horizontal, climb, descent) capped at a goal's speed."""
        if speed_m_s is None:
            return self
        return LiveLimits(
            min(self.speed_m_s, speed_m_s),
            min(self.climb_m_s, speed_m_s),
            min(self.descent_m_s, speed_m_s),
            self.accel_m_s2,
            self.yaw_rate_rad_s,
            self.yaw_accel_rad_s2,
        )


def _wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def _derivative_coeffs(co: np.ndarray, order: int) -> np.ndarray:
    """Power-basis coefficients (..., _NC) of the order-th derivative (same width, zero-padded)."""
    out = co
    for _ in range(order):
        out = np.concatenate([out[..., 1:] * np.arange(1, _NC), np.zeros(out.shape[:-1] + (1,))], axis=-1)
    return out


def _horner(co: np.ndarray, s: np.ndarray) -> np.ndarray:
    """co (n, 4, _NC), s (n,) -> (n, 4)."""
    out = co[..., -1]
    for k in range(_NC - 2, -1, -1):
        out = out * s[:, None] + co[..., k]
    return out


def _quintic(p0, v0, a0, p1, duration_s: float) -> np.ndarray:
    """(4, _NC): from (p0, v0, a0) to (p1, 0, 0) in duration_s."""
    T = duration_s
    d = np.asarray(p1, float) - p0
    co = np.zeros((4, _NC))
    co[:, 0], co[:, 1], co[:, 2] = p0, v0, a0 / 2
    co[:, 3] = (20 * d - 12 * v0 * T - 3 * a0 * T**2) / (2 * T**3)
    co[:, 4] = (-30 * d + 16 * v0 * T + 3 * a0 * T**2) / (2 * T**4)
    co[:, 5] = (12 * d - 6 * v0 * T - a0 * T**2) / (2 * T**5)
    return co


def excess(limits: LiveLimits, vel: np.ndarray, acc: np.ndarray) -> tuple[float, str]:
    """The largest ratio of a sampled (n, 4) velocity/acceleration to its limit, and its name."""
    ratios = {
        "horizontal speed": np.hypot(vel[:, 0], vel[:, 1]).max() / limits.speed_m_s,
        "climb rate": max(vel[:, 2].max(), 0.0) / limits.climb_m_s,
        "descent rate": max(-vel[:, 2].min(), 0.0) / limits.descent_m_s,
        "horizontal acceleration": np.hypot(acc[:, 0], acc[:, 1]).max() / limits.accel_m_s2,
        "vertical acceleration": np.abs(acc[:, 2]).max() / limits.accel_m_s2,
        "yaw rate": np.abs(vel[:, 3]).max() / limits.yaw_rate_rad_s,
        "yaw acceleration": np.abs(acc[:, 3]).max() / limits.yaw_accel_rad_s2,
    }
    name = max(ratios, key=ratios.get)
    return float(ratios[name]), name


def _piece_excess(limits: LiveLimits, co: np.ndarray, duration_s: float) -> float:
    """excess() of one piece, with a jerk bound too (the search's own: a goal's acceleration
    builds up over a fraction of a second, never in a kink)."""
    s = np.linspace(0.0, duration_s, _SAMPLES)
    cos = np.broadcast_to(co, (_SAMPLES,) + co.shape)
    ratio = excess(limits, _horner(_derivative_coeffs(cos, 1), s), _horner(_derivative_coeffs(cos, 2), s))[0]
    jerk = np.abs(_horner(_derivative_coeffs(cos, 3), s)).max(axis=0)
    jerk_max = JERK_PER_ACCEL_1_S * np.array([limits.accel_m_s2] * 3 + [limits.yaw_accel_rad_s2])
    return max(ratio, float((jerk / jerk_max).max()))


def _shortest(limits: LiveLimits, build) -> tuple[float, np.ndarray] | None:
    """The shortest duration whose piece build(T) keeps the limits: a geometric scan, then
    bisection below the first feasible duration. None if no duration up to ~1e4 s does."""
    prev, T = None, 0.02
    while T < 2e4:
        if _piece_excess(limits, build(T), T) <= _SEARCH_MARGIN:
            break
        prev, T = T, T * 1.3
    else:
        return None
    if prev is not None:
        lo, hi = prev, T
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _piece_excess(limits, build(mid), mid) <= _SEARCH_MARGIN:
                hi = mid
            else:
                lo = mid
            if hi - lo < 1e-6 * hi:
                break
        T = hi
    return T, build(T)


def clamped_spline(knots_s, values, v0, a0) -> np.ndarray:
    """C2 cubic spline through (knots_s, values (m, 4)) with v = v0, a = a0 at the first knot and
    v = a = 0 at the last: (pieces, 4, _NC) coefficients on the knots plus two free knots placed
    mid-way in the first and last intervals (thirds when there is one interval)."""
    t = np.asarray(knots_s, float)
    y = np.asarray(values, float)
    if len(t) == 2:
        t = np.array([t[0], t[0] + (t[1] - t[0]) / 3, t[0] + 2 * (t[1] - t[0]) / 3, t[1]])
        y = np.array([y[0], y[0], y[1], y[1]])  # the free knots' values are solved for below
    else:
        t = np.concatenate([[t[0], 0.5 * (t[0] + t[1])], t[1:-1], [0.5 * (t[-2] + t[-1]), t[-1]]])
        y = np.concatenate([y[:1], y[:1], y[1:-1], y[-1:], y[-1:]])
    n = len(t) - 1  # intervals; knots 0..n, free values at 1 and n-1
    h = np.diff(t)
    # unknowns: second derivatives M_1..M_{n-1} (M_0 = a0, M_n = 0); the free values follow from
    # the end slopes: y_1 = y_0 + h0 v0 + h0^2 (2 a0 + M_1) / 6, y_{n-1} = y_n + h^2 M_{n-1} / 6
    a0 = np.asarray(a0, float)
    y_fix = y.copy()
    y_fix[1] = y[0] + h[0] * np.asarray(v0, float) + h[0] ** 2 * 2 * a0 / 6
    y_fix[n - 1] = y[n]
    dy = np.zeros(n + 1)  # d y_i / d M_i for the two free knots
    dy[1], dy[n - 1] = h[0] ** 2 / 6, h[-1] ** 2 / 6
    A = np.zeros((n - 1, n + 1))  # columns M_0..M_n; rows the C1 conditions at knots 1..n-1
    rhs = np.zeros((n - 1, 4))
    for r, i in enumerate(range(1, n)):
        A[r, i - 1] += h[i - 1]
        A[r, i] += 2 * (h[i - 1] + h[i])
        A[r, i + 1] += h[i]
        # 6 [(y_{i+1} - y_i) / h_i - (y_i - y_{i-1}) / h_{i-1}], y = y_fix + dy M
        for j, w in ((i + 1, 6 / h[i]), (i, -6 / h[i] - 6 / h[i - 1]), (i - 1, 6 / h[i - 1])):
            rhs[r] += w * y_fix[j]
            A[r, j] -= w * dy[j]
    m_full = np.zeros((n + 1, 4))
    m_full[0] = a0
    rhs -= np.outer(A[:, 0], a0)
    m_full[1:n] = np.linalg.solve(A[:, 1:n], rhs)
    yy = y_fix + dy[:, None] * m_full
    co = np.zeros((n, 4, _NC))
    co[:, :, 0] = yy[:-1]
    co[:, :, 1] = (yy[1:] - yy[:-1]) / h[:, None] - h[:, None] * (2 * m_full[:-1] + m_full[1:]) / 6
    co[:, :, 2] = m_full[:-1] / 2
    co[:, :, 3] = (m_full[1:] - m_full[:-1]) / (6 * h[:, None])
    return co, t


class _Axis:
    """One axis of a LiveReference as a flightspec AxisSignal."""

    def __init__(self, owner: LiveReference, index: int):
        self._owner, self._index = owner, index

    def derivatives(self, t, count: int) -> list:
        return [d[..., self._index] for d in self._owner._eval(np.asarray(t, float), count)]

    def derivative(self, t, order: int = 0):
        return self.derivatives(t, order + 1)[order]


class LiveReference:
    """Holding at eta0 from t0; goto / follow / hold replace what follows their time."""

    def __init__(self, eta0_enu, t0_s: float, limits: LiveLimits):
        eta0 = np.asarray(eta0_enu, float).copy()
        self.limits = limits
        self._starts = np.array([float(t0_s)])
        self._coeffs = np.zeros((1, 4, _NC))
        self._coeffs[0, :, 0] = eta0
        self._durations = np.array([np.inf])
        self._arrival_s = float(t0_s)
        self._cache = None
        self._reference = Reference(_Axis(self, 0), _Axis(self, 1), _Axis(self, 2), _Axis(self, 3))

    @property
    def reference(self) -> Reference:
        return self._reference

    @property
    def pieces(self) -> int:
        return len(self._starts)

    def sample(self, t) -> RefSample:
        return self._reference.sample(t)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(eta, eta', eta'') at t_s, yaw unwrapped (continuous)."""
        p, v, a = self._eval(np.atleast_1d(np.asarray(t_s, float)), 3)
        return p[0], v[0], a[0]

    def moving(self, t_s) -> bool:
        return float(t_s) < self._arrival_s

    def arrival_s(self) -> float:
        return self._arrival_s

    def target_eta_enu(self) -> np.ndarray:
        out = self._coeffs[-1, :, 0].copy()
        out[3] = _wrap(out[3])
        return out

    def check(self, t_s, target_eta_enu, speed_m_s=None) -> str | None:
        """Why a goal cannot be flown as asked, or None."""
        target = np.asarray(target_eta_enu, float)
        if target.shape != (4,) or not np.all(np.isfinite(target[:3])) or np.isinf(target[3]):
            return "the target must be 3 finite coordinates and a yaw (NaN keeps the heading)"
        if speed_m_s is not None:
            if not (math.isfinite(speed_m_s) and speed_m_s > 0):
                return f"speed {speed_m_s!r} m/s must be finite and > 0"
            if speed_m_s > self.limits.speed_m_s:
                return f"speed {speed_m_s:g} m/s above the vehicle's limit {self.limits.speed_m_s:g} m/s"
        return None

    def goto(self, t_s, target_eta_enu, speed_m_s=None) -> float:
        """From the reference's state at t_s to rest at the target (yaw NaN: keep the heading, else
        the short way round); returns the arrival time."""
        reason = self.check(t_s, target_eta_enu, speed_m_s)
        if reason is not None:
            raise ValueError(reason)
        t_s = float(t_s)
        pieces = _goal_pieces(self.limits.capped(speed_m_s), *self.state(t_s), np.asarray(target_eta_enu, float))
        self._replace(t_s, pieces)
        return self._arrival_s

    def hold(self, t_s) -> float:
        """Decelerate within the limits, stop, hold; returns the stop time."""
        t_s = float(t_s)
        self._replace(t_s, _brake_pieces(self.limits, *self.state(t_s)))
        return self._arrival_s

    def check_follow(self, t_s, knots_t_s, etas_enu) -> str | None:
        """Why a timed trajectory cannot be flown from t_s (too fast, malformed), or None."""
        try:
            self._plan_follow(float(t_s), knots_t_s, etas_enu)
        except ValueError as exc:  # TooFast included
            return str(exc)
        return None

    def follow(self, t_s, knots_t_s, etas_enu) -> float:
        """A timed trajectory (knots relative to its start, the first 0): if the reference is not
        at rest on the first point it flies there first (as a goal), then the spline with the
        trajectory's own times; returns the end time, then holds at the last point. Raises
        TooFast (a ValueError) or ValueError and changes nothing."""
        t_s = float(t_s)
        self._replace(t_s, self._plan_follow(t_s, knots_t_s, etas_enu))
        return self._arrival_s

    def _plan_follow(self, t_s, knots_t_s, etas_enu) -> list:
        knots = np.asarray(knots_t_s, float)
        etas = np.array(etas_enu, float)
        if knots.ndim != 1 or len(knots) < 1 or etas.shape != (len(knots), 4):
            raise ValueError("need one time and one [x, y, z, psi] per point")
        if len(knots) > _MAX_POINTS:
            raise ValueError(f"{len(knots)} points, at most {_MAX_POINTS}")
        if not (np.all(np.isfinite(knots)) and np.all(np.isfinite(etas[:, :3])) and not np.isinf(etas[:, 3]).any()):
            raise ValueError("times and positions must be finite (yaw NaN keeps the heading)")
        if np.any(np.diff(knots) <= 0) or knots[0] != 0:
            raise ValueError("times must start at 0 and increase strictly")
        p0, v0, a0 = self.state(t_s)
        pieces = []
        first = etas[0].copy()
        if not np.allclose(np.r_[v0, a0], 0, atol=1e-9) or not np.allclose(
            np.r_[first[:3] - p0[:3], 0 if np.isnan(first[3]) else _wrap(first[3] - p0[3])], 0, atol=1e-6
        ):
            pieces = _goal_pieces(self.limits, p0, v0, a0, first)
            p0 = _end_state(pieces)
        last = p0[3]
        for i, psi in enumerate(etas[:, 3]):  # continuous: each point the short way from the one before
            last = last if np.isnan(psi) else last + _wrap(psi - last)
            etas[i, 3] = last
        etas[0] = p0
        if len(knots) == 1:
            return pieces
        co, tt = clamped_spline(knots, etas, np.zeros(4), np.zeros(4))
        durations = np.diff(tt)
        s = (np.linspace(0.0, 1.0, 33)[None, :] * durations[:, None]).ravel()
        cos = np.repeat(co, 33, axis=0)
        ratio, name = excess(
            self.limits, _horner(_derivative_coeffs(cos, 1), s), _horner(_derivative_coeffs(cos, 2), s)
        )
        if ratio > 1.0:
            raise TooFast(f"the trajectory's {name} reaches {ratio:.2f} x the vehicle's limit")
        return pieces + list(zip(co, durations))

    def _replace(self, t_s: float, pieces: list) -> None:
        """Cut the pieces at t_s, append the new ones and a hold at their end, drop old ones."""
        keep = self._starts < t_s
        keep[0] = True
        starts, co, dur = self._starts[keep], self._coeffs[keep], self._durations[keep].copy()
        dur[-1] = max(t_s - starts[-1], 0.0)
        new_starts, new_co, new_dur = [], [], []
        t = t_s
        for c, d in pieces:
            if c is None or d <= 0:
                continue
            new_starts.append(t)
            new_co.append(c)
            new_dur.append(d)
            t += d
        end_state = _horner(new_co[-1][None], np.array([new_dur[-1]]))[0] if new_co else self.state(t_s)[0]
        hold = np.zeros((4, _NC))
        hold[:, 0] = end_state
        starts = np.concatenate([starts, new_starts, [t]])
        co = np.concatenate([co, np.asarray(new_co).reshape(-1, 4, _NC), hold[None]])
        dur = np.concatenate([dur, new_dur, [np.inf]])
        old = starts + dur < t_s - _HISTORY_S
        old[-1] = False
        self._starts, self._coeffs, self._durations = starts[~old], co[~old], dur[~old]
        self._arrival_s = t
        self._cache = None

    def _eval(self, t: np.ndarray, count: int) -> list:
        """[eta, eta', eta''][:count] at t (shape (n,) or scalar), yaw unwrapped."""
        flat = np.atleast_1d(t).ravel()
        cache = self._cache
        if (
            cache is not None
            and cache[0].shape == flat.shape
            and count <= len(cache[1])
            and np.array_equal(cache[0], flat)
        ):
            out = cache[1]
        else:
            idx = np.clip(np.searchsorted(self._starts, flat, side="right") - 1, 0, len(self._starts) - 1)
            s = np.clip(flat - self._starts[idx], 0.0, self._durations[idx])
            co = self._coeffs[idx]
            out = [_horner(_derivative_coeffs(co, k), s) for k in range(max(count, 3))]
            self._cache = (flat.copy(), out)
        return [o.reshape(np.shape(t) + (4,)) for o in out[:count]]


def _end_state(pieces) -> np.ndarray:
    co, d = pieces[-1]
    return _horner(co[None], np.array([d]))[0]


def _brake_pieces(limits, p0, v0, a0) -> list:
    """To rest from (p0, v0, a0): velocity a cubic Hermite ramp to zero (the stop point follows)."""
    if np.allclose(np.r_[v0, a0], 0, atol=1e-12):
        return []
    found = _shortest(limits, lambda T: _quintic(p0, v0, a0, p0 + T * (v0 / 2 + a0 * T / 12), T))
    if found is None:  # cannot happen from a state within the limits; brake gently all the same
        T = 10.0
        found = (T, _quintic(p0, v0, a0, p0 + T * (v0 / 2 + a0 * T / 12), T))
    return [(found[1], found[0])]


def _goal_pieces(limits, p0, v0, a0, target) -> list:
    """To rest at target (yaw NaN: the present heading, else the short way round): one quintic,
    or braking first where no single quintic from this moving state keeps the limits."""
    target = np.asarray(target, float)

    def resolved(p):
        out = target.copy()
        out[3] = p[3] if np.isnan(target[3]) else p[3] + _wrap(target[3] - p[3])
        return out

    goal = resolved(p0)
    if np.allclose(np.r_[v0, a0, goal - p0], 0, atol=1e-12):
        return []
    found = _shortest(limits, lambda T: _quintic(p0, v0, a0, goal, T))
    if found is not None:
        return [(found[1], found[0])]
    pieces = _brake_pieces(limits, p0, v0, a0)
    p1 = _end_state(pieces)
    zero = np.zeros(4)
    goal = resolved(p1)
    found = _shortest(limits, lambda T: _quintic(p1, zero, zero, goal, T))
    return pieces + [(found[1], found[0])]
