"""Flight metrics from a Trace, shared by `offboard experiment` and `offboard run`.

results.json keys per controller: pos_rmse_m, pos_rmse_after_10s_m, final_abs_err
(mean |e| over the last 5 s, [x, y, z, psi]), max_abs_err_after_10s, solve_ms
{median, p95, p99, max}, steps, solver_failures; the behaviour at the bounds:
solver_fallbacks {shifted, hold} (periods flown on a fallback), saturated_fraction (periods
with some command axis at mu_max), at_projection_limit_fraction (periods with some adaptive
parameter at its projection bound; null without an adaptive law or without the bounds, which
the trace carries as `estimate_bounds`); plus chatter metrics of the command.
"""

from __future__ import annotations

import numpy as np

from offboard.experiment.trace import Trace
from offboard.frames import wrap_pi

SETTLE_S = 10.0
LIMIT_CYCLE_MIN_HZ = 0.2
FINAL_WINDOW_S = 5.0


def percentiles(values) -> dict[str, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
    }


def tracking_error(trace: Trace) -> np.ndarray:
    e = trace.array("eta_ref") - trace.array("eta")
    e[:, 3] = wrap_pi(e[:, 3])
    return e


def chatter(mu: np.ndarray, mu_max, dt: float) -> dict:
    """Fraction of steps at a bound per axis, RMS step-to-step change, dominant frequency."""
    mu_max = np.asarray(mu_max, float)
    at_bound = np.mean(np.abs(mu) >= mu_max * (1 - 1e-6), axis=0) if len(mu) else np.zeros(4)
    dmu = np.diff(mu, axis=0)
    rms_dmu = np.sqrt(np.mean(dmu**2, axis=0)) if len(dmu) else np.zeros(4)
    freqs = []
    for axis in range(4):
        sig = mu[:, axis] - mu[:, axis].mean() if len(mu) > 16 else np.zeros(0)
        if sig.size < 16 or np.allclose(sig, 0):
            freqs.append(None)
            continue
        window = np.hanning(sig.size)
        spec = np.abs(np.fft.rfft(sig * window))
        f = np.fft.rfftfreq(sig.size, dt)
        # below 0.2 Hz is the mission itself: the Table 2 reference (0.02-0.04 Hz) and the
        # disturbance pattern (eq. 41 steps every 5 s); the limit cycles to be flagged sit above it
        band = f > LIMIT_CYCLE_MIN_HZ
        if not band.any():
            freqs.append(None)
            continue
        peak = np.argmax(spec[band])
        amplitude = 2 * spec[band][peak] / window.sum()
        # a limit cycle: a narrow peak that dominates the band and swings a good part of the range
        ratio = spec[band][peak] / (np.sqrt(np.mean(spec[band] ** 2)) + 1e-12)
        freqs.append(float(f[band][peak]) if ratio > 6.0 and amplitude > 0.1 * mu_max[axis] else None)
    return {
        "at_bound_fraction": [float(v) for v in at_bound],
        "rms_step_change": [float(v) for v in rms_dmu],
        "limit_cycle_hz": freqs,
    }


def at_bounds(trace: Trace, mu_max) -> dict:
    """Fallbacks, saturated fraction and time with the adaptive estimate at its projection bound."""
    fallback = [str(f) for f in trace.rows["fallback"]]
    mu = trace.array("mu")
    mu_max = np.asarray(mu_max, float)
    saturated = np.any(np.abs(mu) >= mu_max * (1 - 1e-6), axis=1) if len(mu) else np.zeros(0, bool)
    limit = None
    bounds = getattr(trace, "estimate_bounds", None)
    xi = trace.array("xi_hat")
    if bounds is not None and len(xi) and np.all(np.isfinite(xi)):
        bounds = np.asarray(bounds, float)
        pinned = (bounds > 0) & (np.abs(xi) >= bounds * (1 - 1e-6))
        limit = float(np.mean(np.any(pinned, axis=1)))
    return {
        "solver_fallbacks": {"shifted": fallback.count("shifted"), "hold": fallback.count("hold")},
        "saturated_fraction": float(np.mean(saturated)) if saturated.size else 0.0,
        "at_projection_limit_fraction": limit,
    }


def summarize(trace: Trace, mu_max) -> dict:
    t = trace.array("t")
    if len(trace) == 0:
        return {"steps": 0, "solver_failures": 0}
    e = tracking_error(trace)
    pos_err = np.linalg.norm(e[:, :3], axis=1)
    after = t >= t[0] + SETTLE_S
    final = t >= t[-1] - FINAL_WINDOW_S

    def rmse(mask):
        return float(np.sqrt(np.mean(pos_err[mask] ** 2))) if mask.any() else float("nan")

    ok = np.asarray(trace.rows["ok"], bool)
    return {
        "pos_rmse_m": rmse(np.ones_like(after)),
        "pos_rmse_after_10s_m": rmse(after),
        "final_abs_err": [float(v) for v in np.abs(e[final]).mean(axis=0)],
        "max_abs_err_after_10s": [float(v) for v in (np.abs(e[after]).max(axis=0) if after.any() else [np.nan] * 4)],
        "solve_ms": percentiles(trace.array("solve_ms")),
        "step_ms": percentiles(trace.array("step_ms")),
        "iterations_median": float(np.median(trace.array("iterations"))),
        "steps": int(len(trace)),
        "solver_failures": int((~ok).sum()),
        **at_bounds(trace, mu_max),
        "chatter": chatter(trace.array("mu"), mu_max, trace.dt),
    }
