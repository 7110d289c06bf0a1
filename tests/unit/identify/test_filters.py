"""The zero-phase filter against independent references, and the regressor table against eq. (6)."""

import numpy as np

from offboard.identify.filters import ZeroPhaseFilter, _kernel, first_order_lag, white_noise_std
from offboard.identify.regression import COLUMNS, factor_value
from offboard.model.forms import regressor_Y

DT = 1 / 30


def test_filtered_derivative_is_the_derivative_of_the_filtered_signal():
    f = ZeroPhaseFilter(DT, 1.5)
    t = np.arange(0, 20, DT)
    w = 2.0
    x = np.sin(w * t)
    v = f.valid(len(t))
    gain = np.sum(f.smoothing_taps() * np.cos(w * np.arange(-f.half_taps, f.half_taps + 1) * DT))
    # zero phase: F[sin] = G sin exactly; F[x_dot] = G w cos up to the kernel's sampling error (~1e-5)
    np.testing.assert_allclose(f.smooth(x)[v], gain * x[v], atol=1e-9)
    np.testing.assert_allclose(f.derivative(x)[v], gain * w * np.cos(w * t[v]), atol=5e-5)


def test_held_input_matches_a_fine_quadrature_of_the_staircase():
    f = ZeroPhaseFilter(DT, 1.5)
    t = np.arange(0, 10, DT)
    mu = np.sin(1.7 * t) + 0.3 * np.cos(5.0 * t)
    up = 400
    h = DT / up
    lags = np.arange(-(f.half_taps + 2) * up, (f.half_taps + 2) * up + 1)
    kern = _kernel(lags * h, f.length_s) * h
    for delay in (0.0, 0.013, 0.05):
        y = f.held_input(mu, delay)
        k = 150
        s = t[k] - lags * h  # u(t_k - s)
        idx = np.floor((s - delay) / DT + 1e-9).astype(int)  # held sample at that time
        ref = np.sum(kern * mu[np.clip(idx, 0, len(mu) - 1)])
        # midpoint-free quadrature of a staircase: error ~ jumps x h
        np.testing.assert_allclose(y[k], ref, atol=2e-3)


def test_first_order_lag_reaches_the_analytic_sine_response():
    t = np.arange(0, 10, DT)
    tau, w = 0.2, 2.0
    y = first_order_lag(np.sin(w * t), DT, tau)
    steady = (np.sin(w * t) - w * tau * np.cos(w * t)) / (1 + (w * tau) ** 2)
    np.testing.assert_allclose(y[90:], steady[90:], atol=1e-3)  # FOH at dt: O((w dt)^2)


def test_white_noise_estimate():
    t = np.arange(0, 60, DT)
    x = np.sin(t)[:, None] + 0.05 * np.random.default_rng(1).standard_normal((len(t), 1))
    np.testing.assert_allclose(white_noise_std(x), [0.05], rtol=0.1)  # MAD of 1800 samples: ~3 %


def test_column_table_reproduces_regressor_Y():
    rng = np.random.default_rng(3)
    for _ in range(20):
        d, nu, xi = rng.normal(size=4), rng.normal(size=4), rng.normal(size=19)
        ab = tuple(rng.normal(size=2))
        sig = {
            "d1": d[0],
            "d2": d[1],
            "d3": d[2],
            "d4": d[3],
            "v1": nu[0],
            "v2": nu[1],
            "v3": nu[2],
            "v4": nu[3],
            "wv1": nu[3] * nu[0],
            "wv2": nu[3] * nu[1],
            "ww": nu[3] ** 2,
        }
        ours = np.zeros(4)
        for c in COLUMNS:
            ours[c.row] += sig[c.signal] * factor_value(c.factor, ab) * xi[c.index]
        np.testing.assert_allclose(ours, regressor_Y(d, nu, ab) @ xi, atol=1e-12)
