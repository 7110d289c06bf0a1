"""The reported velocity made consistent with the reported position.

The paper's kinematics eta_dot = J(psi) nu take nu to be the velocity the position moves with.
An autopilot's estimator need not deliver that: its LOCAL_POSITION_NED velocity can drift
away from the derivative of the position it reports next to it (docs/autopilots.md, section 5).
The autopilot's velocity loop holds its own velocity estimate at the setpoint, so the vehicle
then drifts by that bias, and nothing in the model sees it: the momentum observer is fed the
very velocity the loop already holds, and only the NMPC's position feedback is left to fight
a drift that moves with the flight.

VelocityBias estimates the bias w per world axis (east, north, up) from the positions, with a
second-order complementary filter (natural frequency 1 / tau, damping 1/sqrt(2)):

    p_hat' = v + w_hat + 2 zeta omega (p - p_hat),    w_hat' = omega^2 (p - p_hat)

which needs no differentiation of the position. BiasCorrectedStack hands the controller
nu + R(psi)^T w_hat: the state then moves as its position does, and what the autopilot's loop
makes of the bias appears to the model as a slow disturbance on the velocity dynamics, which
the observer and the adaptive law estimate (nominal has only its position feedback).
Where the two agree (sitl-plant) w_hat stays near zero. Even a small bias matters: it is what
is left of mod's error and of the adaptive law's offset (the bias over Lambda) once the rest is
compensated.
"""

from __future__ import annotations

import numpy as np

from offboard.controllers.contract import ControlStackLike, StackWrapper
from offboard.controllers.stack import ControlStep
from offboard.frames import vel_body_flu_to_world_enu_m_s, vel_world_enu_to_body_flu_m_s

ZETA = 1.0 / np.sqrt(2.0)


class VelocityBias:
    """Pure: update(t, position_enu, velocity_enu) per new measurement -> w_hat (3,)."""

    def __init__(self, tau_s: float):
        if not tau_s > 0:
            raise ValueError(f"velocity bias time constant must be > 0, got {tau_s}")
        self.omega = 1.0 / float(tau_s)
        self.reset()

    def reset(self) -> None:
        self._t = None
        self._p = np.zeros(3)
        self._last = np.zeros(3)
        self.w = np.zeros(3)

    def update(self, t: float, position, velocity) -> np.ndarray:
        p = np.asarray(position, float)
        v = np.asarray(velocity, float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            return self.w.copy()
        if self._t is None:
            self._t, self._p, self._last = float(t), p.copy(), p.copy()
            return self.w.copy()
        dt = float(t) - self._t
        if dt <= 0.0:  # the same measurement again (no new position since)
            return self.w.copy()
        if dt > 0.5:  # a gap in the stream: start again from here, keeping w_hat
            self._t, self._p, self._last = float(t), p.copy(), p.copy()
            return self.w.copy()
        # semi-implicit Euler in sub-steps of omega * h <= 0.1 (a loaded host can deliver gaps of
        # several periods; one step of omega * dt near 1 would ring or diverge)
        # (the position between two measurements taken on the line joining them)
        n = int(np.ceil(dt * self.omega / 0.1))
        h = dt / n
        for j in range(n):
            self._p = self._p + (v + self.w) * h
            e = self._last + (p - self._last) * ((j + 1) / n) - self._p
            self._p = self._p + 2 * ZETA * self.omega * h * e
            self.w = self.w + self.omega**2 * h * e
        self._t, self._last = float(t), p.copy()
        return self.w.copy()


class BiasCorrectedStack(StackWrapper):
    """A (guarded) ControlStack fed nu + R(psi)^T w_hat instead of the reported nu."""

    def __init__(self, stack: ControlStackLike, tau_s: float):
        super().__init__(stack)
        self.bias = VelocityBias(tau_s)

    def reset(self) -> None:
        self.inner.reset()
        self.bias.reset()

    def corrected(self, t_meas: float, eta, nu) -> np.ndarray:
        eta = np.asarray(eta, float)
        nu = np.asarray(nu, float)
        w = self.bias.update(t_meas, eta[:3], vel_body_flu_to_world_enu_m_s(nu[:3], eta[3]))
        out = nu.copy()
        out[:3] += vel_world_enu_to_body_flu_m_s(w, eta[3])
        return out

    def step(self, t: float, eta, nu, state_age_s: float = 0.0) -> ControlStep:
        return self.inner.step(t, eta, self.corrected(t - state_age_s, eta, nu), state_age_s)
