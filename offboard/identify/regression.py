"""Least-squares identification of xi from filtered signals (pure numpy).

eq. (6) row by row: every parameter appears in exactly one row of Y, so the four axes are
four independent regressions, F[mu_i] = sum_j F[Y_ij] xi_j (F: filters.ZeroPhaseFilter on
both sides). Parameters are set aside, keeping their prior value, when
  - their column is structurally zero for the offsets (a, b) (with a = b = 0: xi6, xi7, xi8,
    xi12, xi15, xi17, xi18), or xi8 when a^2 + b^2 > 0 (it only enters as xi8 (a^2+b^2) + xi9,
    so xi9 takes the sum);
  - the log does not excite their column: its noise-corrected RMS is below `min_excitation`
    (in the column's units) or below 3x its filtered noise;
  - they cannot be told apart from another column of the same row: the weakest singular
    direction of the row's unit-RMS regressor has 1/condition below 1/max_condition; the
    parameter dominating that direction is set aside and the test repeated.
The measured columns carry filtered measurement noise (errors in variables), which would
bias every estimate toward zero; its variance, known from the noise level estimated from
the log and the filter's gains, is subtracted from the Gram (bias-compensated LS).
The rest are fitted by ridge regression toward the prior: in unit-RMS coordinates
theta_j = s_j xi_j (s_j the column RMS),
    minimise  (1/N) |Phi_n theta - y|^2 + ridge |theta - theta_prior|^2,
so `ridge` is the prior's pull relative to the information of one fully excited column
(1e-6 by default: negligible for an excited parameter, decisive for a nearly dead one).
Standard errors come from the residual variance, inflated by N / N_eff with N_eff from the
residuals' autocorrelation (filtered residuals are not independent sample to sample).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from offboard.model.forms import inertia_M

N_XI = 19
AXIS_NAMES = ("forward (u_l)", "lateral (u_m)", "vertical (u_n)", "yaw (omega)")
ACCEL_UNITS = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2")


@dataclass(frozen=True)
class Column:
    """Parameter xi_(index+1): row of eq. (6), the signal it multiplies and the offset factor."""

    index: int
    row: int
    signal: str  # key into the signal table built by `filtered_signals`
    factor: str  # "1", "a", "b" or "a2b2"
    meaning: str


# Y of eq. (6) (offboard/model/forms.py regressor_Y), one entry per parameter
COLUMNS = (
    Column(0, 0, "d1", "1", "forward inertia"),
    Column(1, 0, "d4", "b", "yaw acceleration into forward (x b)"),
    Column(2, 1, "d2", "1", "lateral inertia"),
    Column(3, 1, "d4", "a", "yaw acceleration into lateral (x a)"),
    Column(4, 2, "d3", "1", "vertical inertia"),
    Column(5, 3, "d1", "b", "forward acceleration into yaw (x b)"),
    Column(6, 3, "d2", "a", "lateral acceleration into yaw (x a)"),
    Column(7, 3, "d4", "a2b2", "yaw inertia, offset part (x a^2+b^2)"),
    Column(8, 3, "d4", "1", "yaw inertia"),
    Column(9, 0, "v1", "1", "forward damping"),
    Column(10, 0, "wv2", "1", "omega u_m coupling into forward"),
    Column(11, 0, "ww", "a", "omega^2 into forward (x a)"),
    Column(12, 1, "wv1", "1", "omega u_l coupling into lateral"),
    Column(13, 1, "v2", "1", "lateral damping"),
    Column(14, 1, "ww", "b", "omega^2 into lateral (x b)"),
    Column(15, 2, "v3", "1", "vertical damping"),
    Column(16, 3, "wv1", "a", "omega u_l into yaw (x a)"),
    Column(17, 3, "wv2", "b", "omega u_m into yaw (x b)"),
    Column(18, 3, "v4", "1", "yaw damping"),
)
SIGNAL_UNITS = {
    "d1": "m/s^2",
    "d2": "m/s^2",
    "d3": "m/s^2",
    "d4": "rad/s^2",
    "v1": "m/s",
    "v2": "m/s",
    "v3": "m/s",
    "v4": "rad/s",
    "wv1": "rad/s m/s",
    "wv2": "rad/s m/s",
    "ww": "rad^2/s^2",
}
SIGNAL_WORDS = {
    "d1": "forward acceleration",
    "d2": "lateral acceleration",
    "d3": "vertical acceleration",
    "d4": "yaw acceleration",
    "v1": "forward velocity",
    "v2": "lateral velocity",
    "v3": "vertical velocity",
    "v4": "yaw rate",
    "wv1": "yaw rate x forward velocity",
    "wv2": "yaw rate x lateral velocity",
    "ww": "yaw rate squared",
}


def factor_value(factor: str, offset_ab) -> float:
    a, b = offset_ab
    return {"1": 1.0, "a": a, "b": b, "a2b2": a * a + b * b}[factor]


@dataclass(frozen=True)
class Signals:
    """Filtered signals on the fit samples: y (N, 4) = F[mu], and F[...] of each regressor signal;
    `noise` holds the filtered-noise std of each signal (0 for a noise-free log)."""

    y: np.ndarray
    columns: dict[str, np.ndarray]
    noise: dict[str, float]
    t: np.ndarray

    @property
    def n(self) -> int:
        return len(self.t)


def min_excitation_defaults() -> dict[str, float]:
    """Smallest useful RMS per signal (its units): below it a column carries no information
    worth fitting, whatever the noise."""
    return {
        "d1": 0.05,
        "d2": 0.05,
        "d3": 0.05,
        "d4": 0.05,
        "v1": 0.05,
        "v2": 0.05,
        "v3": 0.05,
        "v4": 0.05,
        "wv1": 0.0025,
        "wv2": 0.0025,
        "ww": 0.0025,
    }


@dataclass(frozen=True)
class FitOptions:
    ridge: float = 1e-6
    max_condition: float = 1e3
    min_snr: float = 3.0
    min_excitation: dict[str, float] = field(default_factory=min_excitation_defaults)
    poor_relative_se: float = 0.1  # flagged "poorly determined" above this standard error / |xi|
    compensate_noise: bool = True  # subtract the estimated filtered-noise variance from the Gram


@dataclass(frozen=True)
class AxisFit:
    row: int
    fitted: tuple[int, ...]
    condition: float
    r2_command: float
    residual_rms: float
    n_eff: float


@dataclass(frozen=True)
class Fit:
    xi: np.ndarray  # (19,) identified, prior where not identifiable
    prior: np.ndarray
    std_err: np.ndarray  # NaN where not fitted
    identifiable: np.ndarray  # (19,) bool
    reasons: dict[int, str]  # parameter index -> why it kept its prior
    warnings: tuple[str, ...]
    axes: tuple[AxisFit, ...]
    condition: float  # of the whole unit-RMS regressor (block diagonal by axis)
    offset_ab: tuple[float, float]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else 0.0


def column_matrix(sig: Signals, idx, offset_ab) -> np.ndarray:
    return (
        np.stack([sig.columns[COLUMNS[j].signal] * factor_value(COLUMNS[j].factor, offset_ab) for j in idx], axis=1)
        if len(idx)
        else np.zeros((sig.n, 0))
    )


def _n_eff(res: np.ndarray) -> float:
    """N / (1 + 2 sum rho_k), summing the residual autocorrelation until it first drops below 0."""
    n = len(res)
    r = res - res.mean()
    var = float(np.dot(r, r))
    if var <= 0 or n < 8:
        return float(n)
    spec = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n] / var
    total = 0.0
    for k in range(1, n // 4):
        if acf[k] <= 0:
            break
        total += acf[k]
    return float(n / (1 + 2 * total))


def fit_xi(sig: Signals, prior, offset_ab=(0.0, 0.0), options: FitOptions = FitOptions()) -> Fit:
    prior = np.asarray(prior, float)
    xi = prior.copy()
    se = np.full(N_XI, np.nan)
    reasons: dict[int, str] = {}
    warnings: list[str] = []
    axes = []
    ab2 = offset_ab[0] ** 2 + offset_ab[1] ** 2
    blocks = []
    for row in range(4):
        candidates = []
        for col in (c for c in COLUMNS if c.row == row):
            j = col.index
            if factor_value(col.factor, offset_ab) == 0.0:
                reasons[j] = (
                    f"structurally zero: its column is {SIGNAL_WORDS[col.signal]} x {col.factor} "
                    f"and the offset is a = {offset_ab[0]:g}, b = {offset_ab[1]:g} m"
                )
                continue
            if j == 7 and ab2 > 0:
                reasons[j] = (
                    "not separable from xi9 by any flight: both multiply the yaw acceleration, "
                    "(xi8 (a^2+b^2) + xi9); xi9 takes the sum"
                )
                continue
            s = sig.columns[col.signal]
            noise = sig.noise.get(col.signal, 0.0)
            signal_rms = float(np.sqrt(max(0.0, _rms(s) ** 2 - noise**2)))
            floor = options.min_excitation.get(col.signal, 0.0)
            if signal_rms < floor or signal_rms < options.min_snr * noise:
                reasons[j] = (
                    f"not excited in this log: {SIGNAL_WORDS[col.signal]} RMS {signal_rms:.3g} "
                    f"{SIGNAL_UNITS[col.signal]} (needs >= {max(floor, options.min_snr * noise):.3g}"
                    + (f", noise {noise:.2g}" if noise > 0 else "")
                    + ")"
                )
                continue
            candidates.append(j)
        y = sig.y[:, row].copy()
        fixed = [c.index for c in COLUMNS if c.row == row and c.index not in candidates]
        # collinearity: drop the parameter dominating the weakest direction until conditioned
        while candidates:
            phi = column_matrix(sig, candidates, offset_ab)
            scale = np.sqrt(np.mean(phi * phi, axis=0))
            sv, vt = np.linalg.svd(phi / scale / np.sqrt(sig.n), full_matrices=False)[1:]
            cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
            if cond <= options.max_condition:
                break
            weak = np.abs(vt[-1])
            drop = candidates[int(np.argmax(weak))]
            partners = [f"xi{candidates[i] + 1}" for i in np.flatnonzero(weak > 0.2) if candidates[i] != drop]
            reasons[drop] = (
                f"not separable in this log from {', '.join(partners) or 'the other columns'} "
                f"(condition {cond:.3g} > {options.max_condition:g}): excite the axes at "
                "distinct frequencies"
            )
            candidates.remove(drop)
            fixed.append(drop)
        phi_fixed = column_matrix(sig, fixed, offset_ab)
        y_free = y - phi_fixed @ prior[fixed] if fixed else y
        if not candidates:
            axes.append(AxisFit(row, (), np.inf, np.nan, _rms(y_free), float(sig.n)))
            continue
        phi = column_matrix(sig, candidates, offset_ab)
        scale = np.sqrt(np.mean(phi * phi, axis=0))
        phin = phi / scale
        theta0 = prior[candidates] * scale
        n = sig.n
        gram = phin.T @ phin / n
        # errors in variables: measured columns carry filtered noise, which inflates the Gram's
        # diagonal by noise^2 and attenuates every estimate; take it out (bias-compensated LS)
        noise2 = (
            np.array(
                [
                    (sig.noise.get(COLUMNS[j].signal, 0.0) * abs(factor_value(COLUMNS[j].factor, offset_ab))) ** 2
                    for j in candidates
                ]
            )
            / scale**2
        )
        if options.compensate_noise and np.any(noise2 > 0):
            corrected = gram - np.diag(noise2)
            if np.all(noise2 < 0.5) and np.all(np.linalg.eigvalsh(corrected) > 0):
                gram = corrected
            else:
                warnings.append(
                    f"{AXIS_NAMES[row]}: noise too large to compensate (up to "
                    f"{100 * float(np.sqrt(noise2.max())):.0f} % of a column's RMS); estimates are "
                    "biased toward zero: fly a stronger excitation or lower --cutoff"
                )
        lhs = gram + options.ridge * np.eye(len(candidates))
        rhs = phin.T @ y_free / n + options.ridge * theta0
        theta = np.linalg.solve(lhs, rhs)
        res = y_free - phin @ theta
        gram_raw = phin.T @ phin / n
        dof = max(1, n - len(candidates))
        sigma2 = float(res @ res) / dof
        n_eff = _n_eff(res)
        inv = np.linalg.inv(lhs)
        cov_theta = sigma2 / n * inv @ gram_raw @ inv * (n / max(n_eff, 1.0))
        est = theta / scale
        xi[candidates] = est
        se[candidates] = np.sqrt(np.diag(cov_theta)) / scale
        sv = np.linalg.svd(phin / np.sqrt(n), compute_uv=False)
        cond = float(sv[0] / sv[-1])
        blocks.append(sv)
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        r2 = 1 - float(res @ res) / ss_tot if ss_tot > 0 else np.nan
        axes.append(AxisFit(row, tuple(candidates), cond, r2, float(np.sqrt(np.mean(res * res))), n_eff))
        for j in candidates:
            if abs(se[j]) > options.poor_relative_se * max(abs(xi[j]), 1e-9):
                warnings.append(
                    f"xi{j + 1} poorly determined: standard error {se[j]:.3g} is "
                    f"{100 * se[j] / max(abs(xi[j]), 1e-9):.0f} % of its value"
                )
    for i in (0, 2, 4, 8):
        if xi[i] <= 0:
            warnings.append(f"xi{i + 1} = {xi[i]:.4g} <= 0 (diagonal of M): the log does not support it; prior kept")
            xi[i] = prior[i]
            reasons[i] = "fitted value not positive (diagonal of M); prior kept"
    try:
        np.linalg.inv(inertia_M(xi, offset_ab))
    except np.linalg.LinAlgError:
        warnings.append("identified M is singular: the prior is returned")
        xi = prior.copy()
    all_sv = np.concatenate(blocks) if blocks else np.array([np.nan])
    condition = float(all_sv.max() / all_sv.min()) if blocks else np.inf
    identifiable = np.array([j not in reasons for j in range(N_XI)])
    return Fit(xi, prior, se, identifiable, reasons, tuple(warnings), tuple(axes), condition, tuple(offset_ab))


def predicted_acceleration(sig: Signals, xi, offset_ab) -> np.ndarray:
    """Filtered nu_dot the model predicts from the command: M^-1 (F[mu] - F[C nu])  (N, 4)."""
    xi = np.asarray(xi, float)
    c_part = np.zeros_like(sig.y)
    for col in COLUMNS[9:]:
        c_part[:, col.row] += sig.columns[col.signal] * factor_value(col.factor, offset_ab) * xi[col.index]
    M = inertia_M(xi, offset_ab)
    return np.linalg.solve(M, (sig.y - c_part).T).T


def measured_acceleration(sig: Signals) -> np.ndarray:
    return np.stack([sig.columns[k] for k in ("d1", "d2", "d3", "d4")], axis=1)


def fit_quality(measured: np.ndarray, predicted: np.ndarray) -> dict[str, list[float]]:
    """Per axis: R^2 = 1 - SS_res / SS_tot and NRMSE = |y - y_hat| / |y - mean(y)| (MATLAB's)."""
    r2, nrmse, rmse = [], [], []
    for i in range(measured.shape[1]):
        y, yh = measured[:, i], predicted[:, i]
        ss_res = float(np.sum((y - yh) ** 2))
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        r2.append(1 - ss_res / ss_tot if ss_tot > 0 else float("nan"))
        nrmse.append(float(np.sqrt(ss_res / ss_tot)) if ss_tot > 0 else float("nan"))
        rmse.append(float(np.sqrt(ss_res / len(y))))
    return {"r2": r2, "nrmse": nrmse, "rmse": rmse}
