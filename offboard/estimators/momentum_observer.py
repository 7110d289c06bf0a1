"""Momentum observer of the external "velocities" (section VI), in exact discrete time.

With M constant, p = M nu obeys p_dot = mu + d - C(nu) nu  (eq. 40), so the observer of
eqs. (32)-(34) reduces to  d_hat_dot = K_o (d - d_hat)  (eq. 35): a first-order,
decoupled low-pass estimate of d with time constant 1/K_o. There is no C^T nu term:
that comes from manipulators, where M depends on the configuration (docs/derivation.md).

Per control period the momentum balance gives the period-average disturbance
    r_k = (p_k - p_{k-1}) / dt - mu_applied + mean(C nu)
and the filter is discretised exactly for a piecewise-constant input,
    d_hat_k = d_hat_{k-1} + (1 - exp(-K_o dt)) (r_k - d_hat_{k-1}),
which is the integrated form (34) sampled, without differentiating measured velocity
twice. `mu_applied` is the command that acted over the period (the delayed one on an
autopilot with dead time), supplied by the caller.
"""

from __future__ import annotations

import numpy as np

from offboard.model.forms import coriolis_C, inertia_M


class MomentumObserver:
    def __init__(self, xi, offset_ab, K_o, dt: float):
        self.xi = np.asarray(xi, float)
        self.offset_ab = tuple(offset_ab)
        self.M = inertia_M(self.xi, self.offset_ab)
        self.K_o = np.asarray(K_o, float)
        self.dt = float(dt)
        self.alpha = 1.0 - np.exp(-self.K_o * self.dt)  # per-axis discrete gain
        self.reset()

    def reset(self) -> None:
        self.d_hat = np.zeros(4)  # mu_hat_ext, command units (m/s, rad/s)
        self._p_prev: np.ndarray | None = None
        self._cnu_prev: np.ndarray | None = None

    def restart(self) -> None:
        """After a gap in the measurements: keep d_hat, forget the last momentum sample (the
        next step would otherwise difference momentum across the whole gap as one period)."""
        self._p_prev = None
        self._cnu_prev = None

    def retune(self, K_o) -> None:
        """A new gain from the next step on; the estimate and the last sample are kept."""
        self.K_o = np.asarray(K_o, float)
        self.alpha = 1.0 - np.exp(-self.K_o * self.dt)

    @property
    def last_sample(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(p, C(nu) nu) of the velocity folded in last; None after reset() or restart()."""
        return None if self._p_prev is None else (self._p_prev, self._cnu_prev)

    def load_state(self, d_hat: np.ndarray, p: np.ndarray, cnu: np.ndarray) -> None:
        """Take the state a step computed elsewhere left (the compiled period,
        controllers/step_function.py): the estimate and the sample (p, C(nu) nu) it ended on."""
        self.d_hat, self._p_prev, self._cnu_prev = d_hat, p, cnu

    def step(self, nu: np.ndarray, mu_applied: np.ndarray) -> np.ndarray:
        """Fold in the velocity measured now and the command that acted since the last call."""
        nu = np.asarray(nu, float)
        p = self.M @ nu
        cnu = coriolis_C(self.xi, nu, self.offset_ab) @ nu
        if self._p_prev is not None:
            residual = (p - self._p_prev) / self.dt - np.asarray(mu_applied, float) + 0.5 * (cnu + self._cnu_prev)
            if np.all(np.isfinite(residual)):
                self.d_hat = self.d_hat + self.alpha * (residual - self.d_hat)
        self._p_prev, self._cnu_prev = p, cnu
        return self.d_hat.copy()
