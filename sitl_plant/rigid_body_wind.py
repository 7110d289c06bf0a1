"""Wind for the 6-DoF plant: a mean vector plus Dryden turbulence (numpy only, no I/O).

Dryden (MIL-F-8785C, low altitude): each component is white noise shaped by

    u (along the mean wind):  H_u(s) = 1 / (1 + T_u s)
    v, w:                     H(s)   = (1 + sqrt(3) T s) / (1 + T s)^2,   T = L / V

with length scales L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h, L in feet) and V the
speed at which the frozen turbulence is carried past the vehicle (the mean wind speed,
at least V_MIN_M_S so that a hover in calm mean air still sees gusts of finite length).
The filters are discretised exactly (zero-order hold) and scaled so that each component's
stationary standard deviation is the requested intensity sigma; u is along the horizontal
mean wind, v across it, w vertical. Seeded: the same seed gives the same gusts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FT_PER_M = 1.0 / 0.3048
V_MIN_M_S = 2.0
ALT_MIN_M = 3.0  # the low-altitude model's lower end (10 ft)


@dataclass(frozen=True)
class WindSpec:
    """Mean wind (ENU, m/s; the velocity of the air) and turbulence intensities sigma (m/s)."""

    mean_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  # u (along), v (across), w (vertical)
    altitude_m: float = 5.0  # for the Dryden length scales
    seed: int = 0

    def __post_init__(self):
        if len(self.mean_enu_m_s) != 3 or len(self.sigma_m_s) != 3:
            raise ValueError("wind: mean and sigma need 3 components each")
        for name, values in (("mean", self.mean_enu_m_s), ("turbulence", self.sigma_m_s)):
            for v in values:
                if not math.isfinite(v):
                    raise ValueError(f"wind {name}: {v} is not a finite number")
                if abs(v) > 30.0:
                    raise ValueError(f"wind {name}: {v} m/s is beyond 30 m/s, no multicopter flies in that")
        if min(self.sigma_m_s) < 0:
            raise ValueError(f"wind turbulence: intensities must be >= 0, got {self.sigma_m_s}")
        if not (math.isfinite(self.altitude_m) and 0 < self.altitude_m <= 300):
            raise ValueError(f"wind altitude: must be in (0, 300] m, got {self.altitude_m}")

    @property
    def is_calm(self) -> bool:
        return not any(self.mean_enu_m_s) and not any(self.sigma_m_s)


def length_scales_m(altitude_m: float) -> tuple[float, float, float]:
    """Dryden low-altitude L_u, L_v, L_w (m) at altitude_m."""
    h_ft = max(altitude_m, ALT_MIN_M) * FT_PER_M
    l_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2
    return l_uv / FT_PER_M, l_uv / FT_PER_M, h_ft / FT_PER_M


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = A x + B w (matrix exponential by scaling and squaring)."""
    n = a.shape[0]
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n] = a * dt, b * dt
    k = max(0, int(math.ceil(math.log2(max(np.abs(big).max(), 1e-12)))) + 1)
    m = big / 2**k
    term, out = np.eye(n + 1), np.eye(n + 1)
    for i in range(1, 14):
        term = term @ m / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out[:n, :n], out[:n, n]


def _stationary_cov(ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
    """State covariance of x+ = Ad x + bd n for unit white n (discrete Lyapunov by doubling)."""
    p = np.outer(bd, bd)
    a = ad.copy()
    for _ in range(40):
        p = p + a @ p @ a.T
        a = a @ a
    return p


class DrydenWind:
    """Mean + turbulence, advanced by `sample(dt)` in fixed steps of dt."""

    def __init__(self, spec: WindSpec, dt: float):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"wind step must be > 0, got {dt}")
        self.spec = spec
        self.dt = dt
        self.mean = np.array(spec.mean_enu_m_s, float)
        hor = float(np.hypot(self.mean[0], self.mean[1]))
        self.along = (self.mean[:2] / hor) if hor > 1e-9 else np.array([1.0, 0.0])
        self.airspeed_m_s = max(V_MIN_M_S, float(np.linalg.norm(self.mean)))
        self.rng = np.random.default_rng(spec.seed)
        self._filters = []
        for axis, (length, sigma) in enumerate(zip(length_scales_m(spec.altitude_m), spec.sigma_m_s)):
            t = length / self.airspeed_m_s
            if axis == 0:  # first order
                a, b, c = np.array([[-1.0 / t]]), np.array([1.0 / t]), np.array([1.0])
            else:  # (1 + sqrt3 T s) / (1 + T s)^2 in controllable form
                a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
                b = np.array([0.0, 1.0 / t**2])
                c = np.array([1.0, math.sqrt(3.0) * t])
            ad, bd = _zoh(a, b, dt)
            cov = _stationary_cov(ad, bd)
            scale = sigma / math.sqrt(float(c @ cov @ c)) if sigma > 0 else 0.0
            # start in the stationary distribution, not at rest: gusts from the first step
            x0 = np.linalg.cholesky(cov + 1e-15 * np.eye(len(b))) @ self.rng.standard_normal(len(b))
            self._filters.append([ad, bd, c * scale, x0])
        self.last_enu_m_s = self.mean.copy()

    def _advance(self) -> np.ndarray:
        out = np.zeros(3)
        noise = self.rng.standard_normal(3)
        for i, f in enumerate(self._filters):
            ad, bd, c, x = f
            f[3] = ad @ x + bd * noise[i]
            out[i] = c @ f[3]
        return out

    def sample(self) -> np.ndarray:
        """The wind (ENU, m/s) over the next step."""
        if not any(self.spec.sigma_m_s):
            self.last_enu_m_s = self.mean.copy()
            return self.last_enu_m_s
        u, v, w = self._advance()
        ax, ay = self.along
        gust = np.array([u * ax - v * ay, u * ay + v * ax, w])
        self.last_enu_m_s = self.mean + gust
        return self.last_enu_m_s


def parse_vector(text: str, name: str, allow_scalar: bool = False) -> tuple[float, float, float]:
    """'E,N,U' (or one number if allow_scalar: the same on every axis) -> 3 floats, strictly."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{name}: expected numbers separated by ',', got {text!r}") from None
    if allow_scalar and len(values) == 1:
        values = values * 3
    if len(values) != 3:
        raise ValueError(f"{name}: expected 3 components{' (or one)' if allow_scalar else ''}, got {text!r}")
    return tuple(values)  # type: ignore[return-value]
