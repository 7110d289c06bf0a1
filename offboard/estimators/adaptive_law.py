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

At the command bounds (docs/derivation.md, section 6) the update above integrates an error
that no command can remove, and the estimate winds up. Three guards, all per axis:
- conditional integration: where last period's correction did not reach the vehicle (it was
  clipped by the bounds or the rate limit) the update may not push further that way; and
  while the NMPC's own command sits at a bound it is not the inverse dynamics the derivation
  assumes (it trades one axis for another: at the bound in y it turns the vehicle to borrow
  x), so the parameters of the coupled axes (x, y and yaw through J(psi) and M; z alone) may
  then only shrink, never grow, and the sigma feedback of those axes fades out (in
  SATURATION_FADE_S) and back in (in SATURATION_RECOVER_S) once the NMPC is inside its bounds;
- back-calculation: the bias moves back by antiwindup_rate * M^-1 (what was not applied), so
  the correction settles where the command fits inside what the vehicle can do;
- projection without pinning: in the outer PROJECTION_BAND of each box a leakage ramping up
  to projection_leakage pulls an estimate off the edge once nothing pushes it there. (The box
  is not shrunk to the command range: through M's yaw column, b xi2 and a xi4 with an offset, a large x bias can be
  what cancels the yaw bias's share of the x command.)
The engagement gate compares the error in the body frame, the axes the law acts on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from offboard.frames import wrap_pi
from offboard.model.forms import inertia_M, kinematics_J, kinematics_J_dpsi

N_ADAPTIVE = 12  # [inertia (4), damping (4), bias (4)]
COUPLED = (np.array([0, 1, 3]), np.array([2]))  # axes coupled through J(psi) and M: x, y, yaw; z
PROJECTION_BAND = 0.2  # outer fraction of each bound where the projection leakage acts
SATURATION_FADE_S = 0.1  # time constants of the sigma feedback's weight at / off the bounds
SATURATION_RECOVER_S = 1.0


@dataclass(frozen=True)
class AdaptiveGains:
    Lambda: tuple[float, ...] = (0.2,) * 4
    K_sigma: tuple[float, ...] = (1.0,) * 4
    gamma_inertia: tuple[float, ...] = (0.0,) * 4  # Gamma^-1 per group (adaptation rates)
    gamma_damping: tuple[float, ...] = (0.0,) * 4
    gamma_bias: tuple[float, ...] = (5.0,) * 4
    bound_inertia: float = 1.0  # |xi_hat| bounds of the projection, per group
    bound_damping: float = 2.0
    bound_bias: float = 10.0
    leakage: float = 0.0  # sigma-modification rate (1/s)
    engage_error: tuple[float, ...] = (
        1.5,
        1.5,
        1.5,
        3.2,
    )  # |eta~| (body axes) beyond which the law stands aside (m, rad)
    antiwindup_rate: float = 2.0  # back-calculation rate (1/s) of the bias on the unapplied correction
    projection_leakage: float = 1.0  # leakage (1/s) at a bound, ramping from 0 over PROJECTION_BAND

    @property
    def rates(self) -> np.ndarray:
        return np.concatenate([self.gamma_inertia, self.gamma_damping, self.gamma_bias])

    @property
    def bounds(self) -> np.ndarray:
        return np.repeat([self.bound_inertia, self.bound_damping, self.bound_bias], 4)


@dataclass(frozen=True)
class AdaptiveOutput:
    mu_hat_u: np.ndarray  # command correction (m/s, rad/s)
    sigma: np.ndarray  # sliding variable nu_r - nu
    xi_hat: np.ndarray  # parameters after the update
    d_hat: np.ndarray  # the parametric part expressed as a disturbance estimate (command units)
    at_limit: bool = False  # some parameter at its projection bound after the update


class AdaptiveLaw:
    def __init__(self, xi, offset_ab, gains: AdaptiveGains, dt: float):
        self.offset_ab = tuple(offset_ab)
        self.M = inertia_M(np.asarray(xi, float), self.offset_ab)
        self._M_inv = np.linalg.inv(self.M)
        self.gains = gains
        self.dt = float(dt)
        self._Lambda = np.asarray(gains.Lambda, float)
        self._engage = np.asarray(gains.engage_error, float)
        self._K_sigma = np.asarray(gains.K_sigma, float)
        self._rates = gains.rates
        self.bounds = gains.bounds.astype(float)
        self._axis_of = np.tile(np.arange(4), 3)  # parameter -> the acceleration axis it acts on
        self.reset()

    def reset(self) -> None:
        self.xi_hat = np.zeros(N_ADAPTIVE)
        self._feedback_weight = np.ones(4)  # of the sigma feedback, per axis (saturation fade)

    @property
    def feedback_weight(self) -> np.ndarray:
        """The sigma feedback's weight per axis (1: full; fades toward 0 at the command bounds)."""
        return self._feedback_weight

    def load_state(self, xi_hat: np.ndarray, feedback_weight: np.ndarray) -> None:
        """Take the state a step computed elsewhere left (the compiled period,
        controllers/step_function.py)."""
        self.xi_hat, self._feedback_weight = xi_hat, feedback_weight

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
        (it closes the gap faster than Lambda asks), so the law would fight it and wind up.
        The error is taken in the body frame (forward, lateral, vertical, yaw): the axes
        whose corrections the weight scales."""
        eta = np.asarray(eta, float)
        err = np.asarray(eta_d, float) - eta
        c, s = np.cos(eta[3]), np.sin(eta[3])
        body = np.abs([c * err[0] + s * err[1], -s * err[0] + c * err[1], err[2], wrap_pi(err[3])])
        return np.clip((self._engage - body) / (0.5 * self._engage), 0.0, 1.0)

    def step(self, eta, nu, eta_d, eta_d_dot, eta_d_ddot, unapplied=None, saturated=None) -> AdaptiveOutput:
        """unapplied: the part of last period's correction mu_hat_u the vehicle did not get
        (command units, per axis; zero when nothing was clipped). saturated: per axis, whether
        last period's NMPC command was at its bound."""
        eta = np.asarray(eta, float)
        nu = np.asarray(nu, float)
        nu_r, nu_r_dot = self.reference_velocity(eta, nu, eta_d, eta_d_dot, eta_d_ddot)
        sigma = nu_r - nu
        gate = self.engagement(eta, eta_d)
        Y = self.regressor(nu_r_dot, nu_r)
        if saturated is not None:
            at_bound = np.zeros(4, bool)
            for axes in COUPLED:
                at_bound[axes] = np.any(np.asarray(saturated, bool)[axes])
            tau = np.where(at_bound, SATURATION_FADE_S, SATURATION_RECOVER_S)
            target = np.where(at_bound, 0.0, 1.0)
            self._feedback_weight += (1 - np.exp(-self.dt / tau)) * (target - self._feedback_weight)
        accel = Y @ self.xi_hat + self._feedback_weight * gate * self._K_sigma * sigma
        mu_hat_u = self.M @ accel
        d_hat = -self.M @ (Y @ self.xi_hat)
        if np.all(np.isfinite(sigma)):
            xi_dot = self._rates * (Y.T @ (gate * sigma))
            lost = np.zeros(4) if unapplied is None else np.nan_to_num(np.asarray(unapplied, float))
            if np.any(lost != 0):
                # conditional integration: no further push along a clipped correction
                push = self.M @ (Y @ xi_dot)
                frozen = (lost * push) > 0
                xi_dot[frozen[self._axis_of]] = 0.0
                # back-calculation: the bias gives back what the vehicle could not take
                xi_dot[8:] -= self.gains.antiwindup_rate * (self._M_inv @ lost)
            if saturated is not None:
                for axes in COUPLED:
                    if np.any(np.asarray(saturated, bool)[axes]):
                        grows = np.isin(self._axis_of, axes) & (xi_dot * self.xi_hat > 0)
                        grows |= np.isin(self._axis_of, axes) & (self.xi_hat == 0)
                        xi_dot[grows] = 0.0
            xi_dot -= self._leakage() * self.xi_hat
            self.xi_hat = np.clip(self.xi_hat + self.dt * xi_dot, -self.bounds, self.bounds)
        at_limit = bool(np.any((self.bounds > 0) & (np.abs(self.xi_hat) >= self.bounds * (1 - 1e-9))))
        return AdaptiveOutput(mu_hat_u, sigma, self.xi_hat.copy(), d_hat, at_limit)

    def _leakage(self) -> np.ndarray:
        """Per-parameter leakage rate: the configured one, plus the projection's near a bound."""
        edge = np.abs(self.xi_hat) / np.where(self.bounds > 0, self.bounds, np.inf)
        ramp = np.clip((edge - (1 - PROJECTION_BAND)) / PROJECTION_BAND, 0.0, 1.0)
        return self.gains.leakage + self.gains.projection_leakage * ramp
