"""Adaptive law on a sliding surface (section V), made consistent (docs/derivation.md).

The reference velocity  nu_r = J^-1 (eta_d_dot + Lambda eta~)  (eq. 24) defines the
surface  sigma = nu_r - nu. The model error is parametrised per axis at acceleration
level, a_u = -Y_u xi_u with  Y_u(nu_r_dot, nu_r) = [diag(nu_r_dot), diag(nu_r), I4]
(relative inertia, damping and bias errors: 12 parameters, physically interpretable).
The compensation and the update are

    mu_hat_u = M (Y_u xi_hat + K_sigma sigma)        (eqs. 16/25, with K_r = M K_sigma)
    xi_hat_dot = Gamma^-1 Y_u^T sigma                 (eq. 26)

for which V = 1/2 sigma' P sigma + 1/2 xi~' Gamma P_xi xi~ (P diagonal) gives
V_dot = -sigma' P (M^-1 C + K_sigma) sigma <= 0 when that matrix's symmetric part is
positive definite for some diagonal P (docs/derivation.md, section 3).
Discretised by forward Euler at the control period, with optional leakage and a box
projection so noise or unmodeled lag cannot make the parameters drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from offboard.frames import wrap_pi
from offboard.model.forms import inertia_M, kinematics_J, kinematics_J_dpsi

N_ADAPTIVE = 12   # [inertia (4), damping (4), bias (4)]


@dataclass(frozen=True)
class AdaptiveGains:
    Lambda: tuple[float, ...] = (0.2,) * 4
    K_sigma: tuple[float, ...] = (1.0,) * 4
    gamma_inertia: tuple[float, ...] = (0.0,) * 4   # Gamma^-1 per group (adaptation rates)
    gamma_damping: tuple[float, ...] = (0.0,) * 4
    gamma_bias: tuple[float, ...] = (5.0,) * 4
    bound_inertia: float = 1.0      # |xi_hat| bounds of the projection, per group
    bound_damping: float = 2.0
    bound_bias: float = 10.0
    leakage: float = 0.0            # sigma-modification rate (1/s)
    engage_error: tuple[float, ...] = (1.5, 1.5, 1.5, 3.2)   # |eta~| beyond which the law stands aside (m, rad)

    @property
    def rates(self) -> np.ndarray:
        return np.concatenate([self.gamma_inertia, self.gamma_damping, self.gamma_bias])

    @property
    def bounds(self) -> np.ndarray:
        return np.repeat([self.bound_inertia, self.bound_damping, self.bound_bias], 4)


@dataclass(frozen=True)
class AdaptiveOutput:
    mu_hat_u: np.ndarray      # command correction (m/s, rad/s)
    sigma: np.ndarray         # sliding variable nu_r - nu
    xi_hat: np.ndarray        # parameters after the update
    d_hat: np.ndarray         # the parametric part expressed as a disturbance estimate (command units)


class AdaptiveLaw:
    def __init__(self, xi, offset_ab, gains: AdaptiveGains, dt: float):
        self.offset_ab = tuple(offset_ab)
        self.M = inertia_M(np.asarray(xi, float), self.offset_ab)
        self.gains = gains
        self.dt = float(dt)
        self._Lambda = np.asarray(gains.Lambda, float)
        self._engage = np.asarray(gains.engage_error, float)
        self._K_sigma = np.asarray(gains.K_sigma, float)
        self._rates = gains.rates
        self._bounds = gains.bounds
        self.reset()

    def reset(self) -> None:
        self.xi_hat = np.zeros(N_ADAPTIVE)

    def regressor(self, nu_r_dot: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        return np.hstack([np.diag(nu_r_dot), np.diag(nu_r), np.eye(4)])

    def reference_velocity(self, eta, nu, eta_d, eta_d_dot, eta_d_ddot):
        """nu_r (eq. 24) and its time derivative, both in the body frame."""
        err = np.asarray(eta_d, float) - eta
        err[3] = wrap_pi(err[3])
        J = kinematics_J(eta[3], self.offset_ab)
        w = eta_d_dot + self._Lambda * err
        nu_r = np.linalg.solve(J, w)
        w_dot = eta_d_ddot + self._Lambda * (eta_d_dot - J @ nu)
        dJ = kinematics_J_dpsi(eta[3], self.offset_ab)
        nu_r_dot = np.linalg.solve(J, w_dot - dJ @ nu_r * nu[3])
        return nu_r, nu_r_dot

    def engagement(self, eta, eta_d) -> np.ndarray:
        """Per-axis weight in [0, 1]: 1 near the reference, 0 beyond engage_error.

        Far from the reference the NMPC is not the inverse dynamics the derivation assumes
        (it closes the gap faster than Lambda asks), so the law would fight it and wind up."""
        err = np.abs(np.asarray(eta_d, float) - eta)
        err[3] = abs(wrap_pi(err[3]))
        return np.clip((self._engage - err) / (0.5 * self._engage), 0.0, 1.0)

    def step(self, eta, nu, eta_d, eta_d_dot, eta_d_ddot) -> AdaptiveOutput:
        eta = np.asarray(eta, float)
        nu = np.asarray(nu, float)
        nu_r, nu_r_dot = self.reference_velocity(eta, nu, eta_d, eta_d_dot, eta_d_ddot)
        sigma = nu_r - nu
        gate = self.engagement(eta, eta_d)
        Y = self.regressor(nu_r_dot, nu_r)
        accel = Y @ self.xi_hat + gate * self._K_sigma * sigma
        mu_hat_u = self.M @ accel
        d_hat = -self.M @ (Y @ self.xi_hat)
        if np.all(np.isfinite(sigma)):
            xi_dot = self._rates * (Y.T @ (gate * sigma)) - self.gains.leakage * self.xi_hat
            self.xi_hat = np.clip(self.xi_hat + self.dt * xi_dot, -self._bounds, self._bounds)
        return AdaptiveOutput(mu_hat_u, sigma, self.xi_hat.copy(), d_hat)
