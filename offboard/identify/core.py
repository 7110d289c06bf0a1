"""From a FlightLog to identified xi, dead time and lag (pure numpy; no files, no clocks)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from offboard.identify.filters import ZeroPhaseFilter, first_order_lag, white_noise_std
from offboard.identify.log import FlightLog, LogError
from offboard.identify.regression import (
    Fit,
    FitOptions,
    Signals,
    fit_quality,
    fit_xi,
    measured_acceleration,
    predicted_acceleration,
)


@dataclass(frozen=True)
class IdentifyOptions:
    cutoff_hz: float = 1.5  # F's half-power frequency: above the excitation, below the noise
    delay_s: float | None = None  # None: estimate the input dead time per axis; a number: use it
    max_delay_s: float = 0.6  # dead-time search range [0, max_delay_s]: above an autopilot's dead time
    max_lag_s: float = 0.3  # first-order lag search range
    lag_gain_r2: float = 0.005  # a lag enters the fit of an axis only if it raises that axis' R^2 this much
    limit_margin: float = 1.25  # an acceleration limit is read from the log only where the model asks
    limit_fraction: float = 0.02  # for > margin x the measured peak in more than this fraction of samples
    fit: FitOptions = FitOptions()


@dataclass(frozen=True)
class Timing:
    """Per axis: the input dead time (s) and first-order lag time constant (s) that together
    predict the accelerations best, R^2 of the fit's model (dead time only) and with both."""

    delay_s: tuple[float, ...]
    lag_s: tuple[float, ...]
    r2_no_lag: tuple[float, ...]
    r2_with_lag: tuple[float, ...]
    estimated: bool


@dataclass(frozen=True)
class AccelLimits:
    """Per axis: the peak measured (filtered) acceleration, and whether the log shows it to be a
    limit: the identified model asked for clearly more in a good fraction of the samples."""

    peak: tuple[float, ...]
    reached: tuple[bool, ...]
    asked_fraction: tuple[float, ...]


@dataclass(frozen=True)
class Identification:
    fit: Fit
    fit_delay_s: tuple[float, ...]  # dead time per axis xi was fitted with
    timing: Timing
    quality: dict  # fit_quality on the fit log (filtered accelerations)
    signals: Signals
    predicted: np.ndarray  # (N, 4) filtered acceleration the identified model predicts
    measured: np.ndarray  # (N, 4) filtered measured acceleration
    noise_std: np.ndarray  # (4,) estimated white-noise std of nu per axis
    log: FlightLog
    filter: ZeroPhaseFilter
    fit_lag_s: tuple[float, ...] = (0.0,) * 4  # first-order lag per axis xi was fitted with (0: none helped)
    limits: AccelLimits | None = None


def _noise_std(log: FlightLog) -> np.ndarray:
    parts = [(len(s.t), white_noise_std(s.nu)) for s in log.segments if len(s.t) > 8]
    if not parts:
        return np.zeros(4)
    weights = np.array([n for n, _ in parts], float)
    return np.sqrt(np.sum([w * v**2 for w, (_, v) in zip(weights, parts)], axis=0) / weights.sum())


@dataclass(frozen=True)
class _Prepared:
    """The regressor side, computed once; the input side depends on the delay and lag tried."""

    columns: dict
    noise: dict
    t: np.ndarray
    cuts: tuple  # per segment: (segment, valid slice, skip)


def _prepare(log: FlightLog, filt: ZeroPhaseFilter, max_delay_s: float, skip_s: float, noise_std) -> _Prepared:
    keys = ("d1", "d2", "d3", "d4", "v1", "v2", "v3", "v4", "wv1", "wv2", "ww")
    cols = {k: [] for k in keys}
    ts, cuts = [], []
    skip = int(np.ceil(skip_s / filt.dt_s))
    for seg in log.segments:
        valid = filt.valid(len(seg.t), max_delay_s)
        if valid.stop - valid.start <= skip + 4:
            continue
        nu = seg.nu
        raw = {"wv1": nu[:, 3] * nu[:, 0], "wv2": nu[:, 3] * nu[:, 1], "ww": nu[:, 3] ** 2}
        for i in range(4):
            cols[f"d{i + 1}"].append(filt.derivative(nu[:, i])[valid][skip:])
            cols[f"v{i + 1}"].append(filt.smooth(nu[:, i])[valid][skip:])
        for k, v in raw.items():
            cols[k].append(filt.smooth(v)[valid][skip:])
        ts.append(seg.t[valid][skip:])
        cuts.append((seg, valid, skip))
    if not ts:
        raise LogError(
            f"{log.source}: no stretch of the log is longer than the filter "
            f"({filt.length_s:.2f} s) plus the delay search ({max_delay_s:g} s)"
        )
    sigma = np.asarray(noise_std, float)
    g_s, g_d = filt.noise_gain(), filt.noise_gain(derivative=True)
    ms = np.mean(np.concatenate([s.nu for s in log.segments]) ** 2, axis=0)
    noise = {f"d{i + 1}": float(sigma[i] * g_d) for i in range(4)}
    noise.update({f"v{i + 1}": float(sigma[i] * g_s) for i in range(4)})
    noise["wv1"] = float(g_s * np.sqrt(sigma[3] ** 2 * ms[0] + sigma[0] ** 2 * ms[3]))
    noise["wv2"] = float(g_s * np.sqrt(sigma[3] ** 2 * ms[1] + sigma[1] ** 2 * ms[3]))
    noise["ww"] = float(g_s * 2 * sigma[3] * np.sqrt(ms[3]))
    return _Prepared({k: np.concatenate(v) for k, v in cols.items()}, noise, np.concatenate(ts), tuple(cuts))


def _with_input(prep: _Prepared, filt: ZeroPhaseFilter, delays_s, lags_s=(0.0,) * 4) -> Signals:
    ys = []
    for seg, valid, skip in prep.cuts:
        y = np.empty((valid.stop - valid.start, 4))
        for i in range(4):
            u = filt.held_input_at(seg.t[valid], seg.mu_edges_s, seg.mu_values[:, i], delays_s[i])
            y[:, i] = first_order_lag(u, filt.dt_s, lags_s[i])
        ys.append(y[skip:])
    return Signals(np.concatenate(ys), prep.columns, prep.noise, prep.t)


def filtered_signals(
    log: FlightLog,
    filt: ZeroPhaseFilter,
    delays_s,
    lags_s=(0.0,) * 4,
    max_delay_s: float = 0.0,
    skip_s: float = 0.0,
    noise_std=None,
) -> Signals:
    """Signals on every segment's valid samples (the kernel and the delayed kernel inside the
    segment, and `skip_s` more for a lag's start-up), concatenated."""
    noise_std = np.zeros(4) if noise_std is None else noise_std
    return _with_input(_prepare(log, filt, max_delay_s, skip_s, noise_std), filt, delays_s, lags_s)


def _score(sig: Signals, prior, offset_ab, options: FitOptions) -> np.ndarray:
    """Per axis R^2 of the filtered acceleration the fitted model predicts. (The command
    equation's own R^2 is no criterion once the Gram is noise-compensated: it is then not
    the quantity the estimate minimises, and it favours spurious delays.)"""
    return _score_fit(sig, prior, offset_ab, options)[0]


def _score_fit(sig: Signals, prior, offset_ab, options: FitOptions):
    """(R^2 per axis, the fitted model's own time constant per axis M_ii / C_ii)."""
    fit = fit_xi(sig, prior, offset_ab, options)
    q = fit_quality(measured_acceleration(sig), predicted_acceleration(sig, fit.xi, offset_ab))
    xi = fit.xi
    tau = np.array([xi[0] / xi[9], xi[2] / xi[13], xi[4] / xi[15], xi[8] / xi[18]])
    r2 = np.array(q["r2"], float)
    # a dead time (or lag) at which the axis' inertia or damping comes out negative is no model
    # of a vehicle: a long dead time is otherwise "explained" by a negative inertia
    r2[~(tau > 0)] = np.nan
    return r2, tau


def _peak(grid: np.ndarray, score: np.ndarray) -> float:
    """Grid argmax refined by a parabola through it and its neighbours."""
    k = int(np.nanargmax(score))
    if 0 < k < len(grid) - 1:
        a, b, c = score[k - 1 : k + 2]
        den = a - 2 * b + c
        if den < 0:
            return float(grid[k] + 0.5 * (a - c) / den * (grid[1] - grid[0]))
    return float(grid[k])


def identify(
    log: FlightLog, prior, offset_ab=(0.0, 0.0), options: IdentifyOptions = IdentifyOptions()
) -> Identification:
    """xi at the dead time that predicts the accelerations best; then the (dead time, lag) pair
    that fits best, and xi refitted with it on the axes where the lag clearly helps."""
    filt = ZeroPhaseFilter(log.dt_s, options.cutoff_hz)
    noise = _noise_std(log)
    span = max(options.max_delay_s, options.delay_s or 0.0)
    prep = _prepare(log, filt, span, 5 * options.max_lag_s, noise)

    def score(delays, lags=(0.0,) * 4):
        return _score_fit(_with_input(prep, filt, delays, lags), prior, offset_ab, options.fit)

    estimated = options.delay_s is None
    if estimated:
        grid = np.arange(0.0, options.max_delay_s + 1e-9, filt.dt_s / 4)
        scores = np.array([score((d,) * 4)[0] for d in grid])
        delays = tuple(_peak(grid, scores[:, i]) if np.isfinite(scores[:, i]).any() else 0.0 for i in range(4))
        delays = tuple(float(np.clip(d, 0.0, options.max_delay_s)) for d in delays)
    else:
        delays = (float(options.delay_s),) * 4
    r2_base = score(delays)[0]
    timing = _timing(score, delays, r2_base, estimated, filt.dt_s, options)
    # an autopilot's velocity loop is a dead time plus a lag: where the pair predicts clearly better,
    # xi is fitted with it (the controller's prediction takes both from [autopilot_response])
    use_lag = [
        timing.lag_s[i] > 0 and timing.r2_with_lag[i] >= timing.r2_no_lag[i] + options.lag_gain_r2 for i in range(4)
    ]
    fit_delays = tuple(timing.delay_s[i] if use_lag[i] else delays[i] for i in range(4))
    fit_lags = tuple(timing.lag_s[i] if use_lag[i] else 0.0 for i in range(4))
    sig = _with_input(prep, filt, fit_delays, fit_lags)
    fit = fit_xi(sig, prior, offset_ab, options.fit)
    measured = measured_acceleration(sig)
    predicted = predicted_acceleration(sig, fit.xi, offset_ab)
    return Identification(
        fit,
        fit_delays,
        timing,
        fit_quality(measured, predicted),
        sig,
        predicted,
        measured,
        noise,
        log,
        filt,
        fit_lags,
        accel_limits(measured, predicted, options),
    )


def accel_limits(
    measured: np.ndarray, predicted: np.ndarray, options: IdentifyOptions = IdentifyOptions()
) -> AccelLimits:
    """The acceleration limit per axis where the log shows one: the measured peak (99.5th
    percentile of |filtered acceleration|), counted as a limit only when the fitted model asked
    for more than `limit_margin` x that peak in more than `limit_fraction` of the samples.
    (The filter rounds peaks off, so a peak read from a log that never hit the limit is no limit.)"""
    peak, reached, asked = [], [], []
    for i in range(measured.shape[1]):
        p = float(np.percentile(np.abs(measured[:, i]), 99.5)) if len(measured) else 0.0
        frac = float(np.mean(np.abs(predicted[:, i]) > options.limit_margin * p)) if p > 0 else 0.0
        peak.append(p)
        asked.append(frac)
        reached.append(frac > options.limit_fraction)
    return AccelLimits(tuple(peak), tuple(reached), tuple(asked))


def _timing(score, delays, r2_base, estimated, dt, options: IdentifyOptions) -> Timing:
    """Joint (dead time, lag) per axis: a coarse grid, then local refinements (a lag looks
    like a dead time of about its time constant, so the two are searched together).

    From mu -> nu alone a lag T and the vehicle's own time constant tau = M_ii / C_ii are
    interchangeable ((T s + 1)(tau s + 1) is symmetric), so only T <= tau is accepted: the
    autopilot's lag is taken to be the faster of the two."""
    if not estimated or options.max_lag_s <= 0:
        return Timing(tuple(delays), (0.0,) * 4, tuple(map(float, r2_base)), tuple(map(float, r2_base)), estimated)
    d_step, l_step = dt, options.max_lag_s / 6
    best_d = np.asarray(delays, float).copy()
    best_l = np.zeros(4)
    best = np.asarray(r2_base, float).copy()

    def sweep(d_grids, l_grids):
        for a in range(d_grids.shape[1]):
            for b in range(l_grids.shape[1]):
                r2, tau = score(tuple(d_grids[:, a]), tuple(l_grids[:, b]))
                for i in range(4):
                    ok = np.isfinite(r2[i]) and l_grids[i, b] <= tau[i]
                    if ok and r2[i] > best[i]:
                        best[i], best_d[i], best_l[i] = r2[i], d_grids[i, a], l_grids[i, b]

    d0 = np.arange(0.0, options.max_delay_s + 1e-9, d_step)
    l0 = np.arange(0.0, options.max_lag_s + 1e-9, l_step)
    sweep(np.tile(d0, (4, 1)), np.tile(l0, (4, 1)))
    steps = np.array([-1.0, 0.0, 1.0])
    for _ in range(4):
        d_step, l_step = d_step / 2, l_step / 2
        d_grid = np.clip(best_d[:, None] + d_step * steps, 0.0, options.max_delay_s)
        l_grid = np.clip(best_l[:, None] + l_step * steps, 0.0, options.max_lag_s)
        sweep(d_grid, l_grid)
    return Timing(
        tuple(float(v) for v in best_d),
        tuple(float(v) for v in best_l),
        tuple(float(v) for v in r2_base),
        tuple(float(v) for v in best),
        estimated,
    )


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
    sig = filtered_signals(
        log, filt, ident.fit_delay_s, ident.fit_lag_s, max(ident.fit_delay_s), 5 * max(ident.fit_lag_s), _noise_std(log)
    )
    measured = measured_acceleration(sig)
    predicted = predicted_acceleration(sig, ident.fit.xi, ident.fit.offset_ab)
    return Validation(fit_quality(measured, predicted), measured, predicted, sig.t, log.source)
