"""From a FlightLog to identified xi, dead time and lag (pure numpy; no files, no clocks)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from offboard.identify.filters import ZeroPhaseFilter, first_order_lag, white_noise_std
from offboard.identify.log import FlightLog
from offboard.identify.regression import (Fit, FitOptions, Signals, fit_quality, fit_xi, measured_acceleration,
                                          predicted_acceleration)


@dataclass(frozen=True)
class IdentifyOptions:
    cutoff_hz: float = 1.5          # F's half-power frequency: above the excitation, below the noise
    delay_s: float | None = None    # None: estimate the input dead time per axis; a number: use it
    max_delay_s: float = 0.25       # dead-time search range [0, max_delay_s]
    max_lag_s: float = 0.3          # first-order lag search range (reported, not used in xi)
    fit: FitOptions = FitOptions()


@dataclass(frozen=True)
class Timing:
    """Per axis: input dead time (s) and first-order lag time constant (s) that fit best, and
    the acceleration R^2 at (delay, 0 lag) and at (delay, lag)."""

    delay_s: tuple[float, ...]
    lag_s: tuple[float, ...]
    r2_no_lag: tuple[float, ...]
    r2_with_lag: tuple[float, ...]
    estimated: bool


@dataclass(frozen=True)
class Identification:
    fit: Fit
    timing: Timing
    quality: dict          # fit_quality on the fit log (filtered accelerations)
    signals: Signals
    predicted: np.ndarray  # (N, 4) filtered acceleration the identified model predicts
    measured: np.ndarray   # (N, 4) filtered measured acceleration
    noise_std: np.ndarray  # (4,) estimated white-noise std of nu per axis
    log: FlightLog
    filter: ZeroPhaseFilter


def _noise_std(log: FlightLog) -> np.ndarray:
    parts = [(len(s.t), white_noise_std(s.nu)) for s in log.segments if len(s.t) > 8]
    if not parts:
        return np.zeros(4)
    weights = np.array([n for n, _ in parts], float)
    return np.sqrt(np.sum([w * v**2 for w, (_, v) in zip(weights, parts)], axis=0) / weights.sum())


def filtered_signals(log: FlightLog, filt: ZeroPhaseFilter, delays_s, lags_s=(0.0,) * 4,
                     max_delay_s: float = 0.0, skip_s: float = 0.0, noise_std=None) -> Signals:
    """Signals on every segment's valid samples (the kernel and the delayed kernel inside the
    segment, and `skip_s` more for a lag's start-up), concatenated."""
    keys = ("d1", "d2", "d3", "d4", "v1", "v2", "v3", "v4", "wv1", "wv2", "ww")
    cols = {k: [] for k in keys}
    ys, ts = [], []
    skip = int(np.ceil(skip_s / filt.dt_s))
    for seg in log.segments:
        n = len(seg.t)
        valid = filt.valid(n, max_delay_s)
        if valid.stop - valid.start <= skip + 4:
            continue
        cut = slice(skip, None)
        nu = seg.nu
        raw = {"wv1": nu[:, 3] * nu[:, 0], "wv2": nu[:, 3] * nu[:, 1], "ww": nu[:, 3] ** 2}
        for i in range(4):
            cols[f"d{i + 1}"].append(filt.derivative(nu[:, i])[valid][cut])
            cols[f"v{i + 1}"].append(filt.smooth(nu[:, i])[valid][cut])
        for k, v in raw.items():
            cols[k].append(filt.smooth(v)[valid][cut])
        y = np.empty((valid.stop - valid.start, 4))
        for i in range(4):
            u = filt.held_input(seg.mu[:, i], delays_s[i])[valid]
            y[:, i] = first_order_lag(u, filt.dt_s, lags_s[i])
        ys.append(y[cut])
        ts.append(seg.t[valid][cut])
    if not ts:
        raise ValueError("no segment is long enough for the filter")
    columns = {k: np.concatenate(v) for k, v in cols.items()}
    sigma = np.zeros(4) if noise_std is None else np.asarray(noise_std, float)
    g_s, g_d = filt.noise_gain(), filt.noise_gain(derivative=True)
    nu_all = np.concatenate([s.nu for s in log.segments])
    ms = np.mean(nu_all**2, axis=0)
    noise = {f"d{i + 1}": float(sigma[i] * g_d) for i in range(4)}
    noise.update({f"v{i + 1}": float(sigma[i] * g_s) for i in range(4)})
    noise["wv1"] = float(g_s * np.sqrt(sigma[3] ** 2 * ms[0] + sigma[0] ** 2 * ms[3]))
    noise["wv2"] = float(g_s * np.sqrt(sigma[3] ** 2 * ms[1] + sigma[1] ** 2 * ms[3]))
    noise["ww"] = float(g_s * 2 * sigma[3] * np.sqrt(ms[3]))
    return Signals(np.concatenate(ys), columns, noise, np.concatenate(ts))


def _score(sig: Signals, prior, offset_ab, options: FitOptions) -> np.ndarray:
    """Per axis R^2 of the filtered acceleration the fitted model predicts. (The command
    equation's own R^2 is no criterion once the Gram is noise-compensated: it is then not
    the quantity the estimate minimises, and it favours spurious delays.)"""
    fit = fit_xi(sig, prior, offset_ab, options)
    q = fit_quality(measured_acceleration(sig), predicted_acceleration(sig, fit.xi, offset_ab))
    return np.array(q["r2"])


def _peak(grid: np.ndarray, score: np.ndarray) -> float:
    """Grid argmax refined by a parabola through it and its neighbours."""
    k = int(np.nanargmax(score))
    if 0 < k < len(grid) - 1:
        a, b, c = score[k - 1:k + 2]
        den = a - 2 * b + c
        if den < 0:
            return float(grid[k] + 0.5 * (a - c) / den * (grid[1] - grid[0]))
    return float(grid[k])


def identify(log: FlightLog, prior, offset_ab=(0.0, 0.0), options: IdentifyOptions = IdentifyOptions()
             ) -> Identification:
    filt = ZeroPhaseFilter(log.dt_s, options.cutoff_hz)
    noise = _noise_std(log)
    span = max(options.max_delay_s, options.delay_s or 0.0)
    skip = 3 * options.max_lag_s

    def signals(delays, lags=(0.0,) * 4):
        return filtered_signals(log, filt, delays, lags, span, skip, noise)

    estimated = options.delay_s is None
    if estimated:
        grid = np.arange(0.0, options.max_delay_s + 1e-9, filt.dt_s / 4)
        scores = np.array([_score(signals((d,) * 4), prior, offset_ab, options.fit) for d in grid])
        delays = tuple(_peak(grid, scores[:, i]) if np.isfinite(scores[:, i]).any() else 0.0 for i in range(4))
        delays = tuple(float(np.clip(d, 0.0, options.max_delay_s)) for d in delays)
    else:
        delays = (float(options.delay_s),) * 4
    sig = signals(delays)
    fit = fit_xi(sig, prior, offset_ab, options.fit)
    r2_base = _score(sig, prior, offset_ab, options.fit)
    lag_grid = np.arange(0.0, options.max_lag_s + 1e-9, 0.01)
    lag_scores = np.array([_score(signals(delays, (g,) * 4), prior, offset_ab, options.fit) for g in lag_grid])
    lags, r2_lag = [], []
    for i in range(4):
        if np.isfinite(lag_scores[:, i]).any():
            lags.append(_peak(lag_grid, lag_scores[:, i]))
            r2_lag.append(float(np.nanmax(lag_scores[:, i])))
        else:
            lags.append(0.0)
            r2_lag.append(float("nan"))
    timing = Timing(delays, tuple(float(np.clip(v, 0, options.max_lag_s)) for v in lags),
                    tuple(float(v) for v in r2_base), tuple(r2_lag), estimated)
    measured = measured_acceleration(sig)
    predicted = predicted_acceleration(sig, fit.xi, offset_ab)
    return Identification(fit, timing, fit_quality(measured, predicted), sig, predicted, measured, noise, log, filt)


@dataclass(frozen=True)
class Validation:
    quality: dict
    measured: np.ndarray
    predicted: np.ndarray
    t: np.ndarray
    source: str


def validate(log: FlightLog, ident: Identification, options: IdentifyOptions = IdentifyOptions()) -> Validation:
    """The identified model on another log, with the fit log's dead times and filter cut-off."""
    filt = replace(ident.filter, dt_s=log.dt_s)
    sig = filtered_signals(log, filt, ident.timing.delay_s, (0.0,) * 4, max(ident.timing.delay_s), 0.0,
                           _noise_std(log))
    measured = measured_acceleration(sig)
    predicted = predicted_acceleration(sig, ident.fit.xi, ident.fit.offset_ab)
    return Validation(fit_quality(measured, predicted), measured, predicted, sig.t, log.source)
