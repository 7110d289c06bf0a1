"""The disturbed plant of eq. (40) for in-process simulation (numpy).

State x = [eta (4), nu (4)]; command mu (4) held over the control period (zero-order
hold, as an autopilot does); disturbance d(t) added to the command. Optionally an
autopilot velocity loop (flightspec.autopilot: dead time, lag, acceleration and jerk
limits) sits between the command and eq. (40), as on a real autopilot.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flightspec.autopilot import ResponseSpec, VelocityLoop
from offboard.model.forms import coriolis_C, inertia_M, kinematics_J


class DisturbedPlant:
    """x_dot = [J(psi) nu; M^-1 (mu + d(t) - C(nu) nu)]  (eq. 40, d = S tau_u)."""

    def __init__(self, xi, offset_ab=(0.0, 0.0), response: ResponseSpec | None = None):
        self.xi = np.asarray(xi, float)
        self.offset_ab = tuple(offset_ab)
        self._M_inv = np.linalg.inv(inertia_M(self.xi, self.offset_ab))
        self.loop = VelocityLoop(response) if response is not None and response.active else None

    def derivative(self, x: np.ndarray, mu: np.ndarray, d: np.ndarray) -> np.ndarray:
        eta_dot = kinematics_J(x[3], self.offset_ab) @ x[4:]
        nu_dot = self._M_inv @ (mu + d - coriolis_C(self.xi, x[4:], self.offset_ab) @ x[4:])
        return np.concatenate([eta_dot, nu_dot])

    def step(
        self,
        x: np.ndarray,
        mu: np.ndarray,
        t0: float,
        dt: float,
        disturbance: Callable[[float], np.ndarray],
        substeps: int = 10,
    ) -> np.ndarray:
        """Advance by dt after sending mu at t0; `substeps` internal steps (>= 300 Hz at 30 Hz)."""
        h = dt / substeps
        if self.loop is not None:
            self.loop.push(t0, mu)
            return self._step_through_loop(x, t0, h, substeps, disturbance)
        for i in range(substeps):  # RK4 with mu held
            t = t0 + i * h
            d0, dm, d1 = disturbance(t), disturbance(t + h / 2), disturbance(t + h)
            k1 = self.derivative(x, mu, d0)
            k2 = self.derivative(x + h / 2 * k1, mu, dm)
            k3 = self.derivative(x + h / 2 * k2, mu, dm)
            k4 = self.derivative(x + h * k3, mu, d1)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    def _step_through_loop(self, x, t0, h, substeps, disturbance):
        """Semi-implicit Euler at the sub-step: the limits make the right-hand side non-smooth."""
        x = x.copy()
        for i in range(substeps):
            t = t0 + i * h
            mu_eff = self.loop.effective(t, h)
            accel = self.derivative(x, mu_eff, disturbance(t + h / 2))[4:]
            if self.loop.spec.shapes_acceleration:
                accel = self.loop.shape(accel, h)
            x[4:] = x[4:] + h * accel
            x[:4] = x[:4] + h * (kinematics_J(x[3], self.offset_ab) @ x[4:])
        return x
