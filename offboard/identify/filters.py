"""Zero-phase filtering for equation-error identification (pure numpy).

The same low-pass F is applied to both sides of M nu_dot + C nu = mu, so its pass-band
shape cannot bias the fit: only noise rejection depends on the cut-off. F is a compact
kernel g(s) = 8 / (3 T) cos^4(pi s / T) on |s| <= T/2 (unit area, g, g' and g'' vanish at
the ends), applied as a sum over samples:

    F[x](t_k)     = dt sum_j g(j dt)  x(t_k - j dt)
    F[x_dot](t_k) = dt sum_j g'(j dt) x(t_k - j dt)      (integration by parts: no
                                                           finite difference of x)
    F[u](t_k)     = sum_l w_l mu_(k-l),  w_l = Gc(l dt - tau) - Gc((l - 1) dt - tau)

the last one exact for the zero-order-held command u (mu_k from t_k + tau to t_(k+1) + tau),
Gc being the integral of g: this is where a dead time tau enters, at any fraction of dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np


def _kernel(s, T):
    x = np.clip(np.asarray(s, float) * math.pi / T, -math.pi / 2, math.pi / 2)
    return 8.0 / (3.0 * T) * np.cos(x) ** 4


def _kernel_dot(s, T):
    x = np.clip(np.asarray(s, float) * math.pi / T, -math.pi / 2, math.pi / 2)
    return -8.0 / (3.0 * T) * 4.0 * np.cos(x) ** 3 * np.sin(x) * math.pi / T


def _kernel_integral(s, T):
    """Gc(s) = integral of g from -T/2 to s (0 below the support, 1 above)."""
    x = np.clip(np.asarray(s, float) * math.pi / T, -math.pi / 2, math.pi / 2)
    return 0.5 + 8.0 / (3.0 * math.pi) * (3.0 * x / 8.0 + np.sin(2 * x) / 4.0 + np.sin(4 * x) / 32.0)


@cache
def _half_power_product() -> float:
    """f_3dB * T for the cos^4 kernel (its frequency response is a function of f T only)."""
    s = np.linspace(-0.5, 0.5, 4001)
    g = _kernel(s, 1.0)
    ds = s[1] - s[0]

    def gain(f):
        return float(np.sum(g * np.cos(2 * math.pi * f * s)) * ds)

    lo, hi = 0.01, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gain(mid) > 1 / math.sqrt(2) else (lo, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class ZeroPhaseFilter:
    """F at sample period dt_s with half-power frequency cutoff_hz (length T = c / cutoff)."""

    dt_s: float
    cutoff_hz: float

    @property
    def length_s(self) -> float:
        return _half_power_product() / self.cutoff_hz

    @property
    def half_taps(self) -> int:
        return int(math.ceil(0.5 * self.length_s / self.dt_s))

    def _lags(self) -> np.ndarray:
        m = self.half_taps
        return np.arange(-m, m + 1) * self.dt_s

    def smoothing_taps(self) -> np.ndarray:
        return self.dt_s * _kernel(self._lags(), self.length_s)

    def derivative_taps(self) -> np.ndarray:
        return self.dt_s * _kernel_dot(self._lags(), self.length_s)

    def input_taps(self, delay_s: float) -> tuple[np.ndarray, int]:
        """Weights w_l for lags l = l0 .. l0 + len - 1 of a zero-order-held input delayed by delay_s."""
        T, dt = self.length_s, self.dt_s
        l0 = int(math.floor((-T / 2 + delay_s) / dt))
        l1 = int(math.ceil((T / 2 + delay_s) / dt)) + 1
        lags = np.arange(l0, l1 + 1)
        w = _kernel_integral(lags * dt - delay_s, T) - _kernel_integral((lags - 1) * dt - delay_s, T)
        return w, l0

    def valid(self, n: int, max_delay_s: float = 0.0) -> slice:
        """The samples whose kernel (and, for inputs, delayed kernel) lies inside the record."""
        m = self.half_taps
        extra = int(math.ceil(max_delay_s / self.dt_s)) + 1
        return slice(m + extra, n - m - 1)

    # -- applying it: x has shape (n,) or (n, k); the output keeps the input's length, with
    #    NaN where the kernel reaches past the record (use `valid` to cut) ------------------
    def _apply_lagged(self, x: np.ndarray, taps: np.ndarray, l0: int) -> np.ndarray:
        """y_k = sum_i taps[i] x_(k - l0 - i); NaN where a tap falls outside the record."""
        x = np.asarray(x, float)
        out = np.zeros(x.shape)
        n = x.shape[0]
        for i, w in enumerate(taps):
            lag = l0 + i
            lo, hi = max(0, lag), min(n, n + lag)
            if hi > lo:
                out[lo:hi] += w * x[lo - lag : hi - lag]
        out[: min(n, max(0, l0 + len(taps) - 1))] = np.nan
        out[max(0, min(n, n + l0)) :] = np.nan
        return out

    def smooth(self, x: np.ndarray) -> np.ndarray:
        return self._apply_lagged(x, self.smoothing_taps(), -self.half_taps)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return self._apply_lagged(x, self.derivative_taps(), -self.half_taps)

    def held_input(self, mu: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
        taps, l0 = self.input_taps(delay_s)
        return self._apply_lagged(mu, taps, l0)

    def held_input_at(
        self, t_eval: np.ndarray, edges_s: np.ndarray, values: np.ndarray, delay_s: float = 0.0
    ) -> np.ndarray:
        """F[u](t_eval) for u = values[j] from edges_s[j] + delay_s to the next edge: the exact
        form for irregular command times (a loaded companion's), by summation of the steps,
        F[u](t) = v_(j0-1) + sum_(j in window) (v_j - v_(j-1)) Gc(t - e_j - delay)."""
        T = self.length_s
        e = np.asarray(edges_s, float) + delay_s
        v = np.asarray(values, float)
        t_eval = np.asarray(t_eval, float)
        lo = np.searchsorted(e, t_eval - T / 2, side="left")
        hi = np.searchsorted(e, t_eval + T / 2, side="right")
        width = int(np.max(hi - lo)) if len(t_eval) else 0
        dv = np.diff(v, axis=0, prepend=np.zeros((1,) + v.shape[1:]))
        base = np.where((lo > 0)[:, None] if v.ndim > 1 else lo > 0, v[np.maximum(lo - 1, 0)], 0.0)
        out = base.astype(float)
        for i in range(width):
            j = lo + i
            inside = j < hi
            jj = np.minimum(j, len(e) - 1)
            g = np.where(inside, _kernel_integral(t_eval - e[jj], T), 0.0)
            out = out + (g[:, None] if v.ndim > 1 else g) * dv[jj]
        return out

    def noise_gain(self, derivative: bool = False) -> float:
        """std of F[n] (or F[n_dot]) for unit white noise n on the samples."""
        taps = self.derivative_taps() if derivative else self.smoothing_taps()
        return float(np.sqrt(np.sum(taps**2)))


def first_order_lag(u: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """y' = (u - y) / tau for u linear between samples (exact first-order hold), y = 0 before
    the record (drop the first few tau). LTI filters commute, so lag(F[u]) = F[lag(u)]; applied
    to an already filtered, smooth input the interpolation error is tiny.

    Recursion y_(k+1) = a y_k + (1 - a) u_k + b (u_(k+1) - u_k), a = exp(-dt/tau),
    b = 1 - tau (1 - a) / dt, run as a convolution with its impulse response cut at 12 tau."""
    u = np.asarray(u, float)
    if tau_s <= 0:
        return u.copy()
    a = math.exp(-dt_s / tau_s)
    b = 1.0 - tau_s * (1.0 - a) / dt_s
    n_taps = max(2, int(math.ceil(12 * tau_s / dt_s)) + 1)
    # impulse response: h_0 = b, h_k = a^(k-1) ((1 - a) - b) + a h_(k-1) ... in closed form:
    k = np.arange(1, n_taps)
    h = np.empty(n_taps)
    h[0] = b
    h[1:] = a ** (k - 1) * (1 - a - b + a * b)
    return np.convolve(u, h)[: len(u)]


def white_noise_std(x: np.ndarray) -> np.ndarray:
    """Noise std per column from second differences (robust: MAD), for white noise on a
    signal sampled much faster than it moves: var(x_(k+1) - 2 x_k + x_(k-1)) = 6 sigma^2."""
    x = np.asarray(x, float)
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(6.0)
