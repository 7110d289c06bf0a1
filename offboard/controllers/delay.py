"""Dead-time awareness for a real autopilot: what the vehicle will do before
our next command can act.

A command sent now acts on axis i only after the autopilot's dead time tau_i (plus its
lag, folded into the dead time as first-order-plus-dead-time). The commands already sent
but not yet acting are known: `predict()` rolls the measured state forward over
max(tau) with them (a Smith predictor), and the NMPC plans from that predicted state.
`applied()` gives the observer the command that actually acted over the last period.
"""

from __future__ import annotations

import collections

import numpy as np

from flightspec.autopilot import ResponseSpec, VelocityLoop
from offboard.model.plant import DisturbedPlant


class DelayCompensator:
    """belief: the autopilot's response as believed; link_s: the link's round trip on top of it."""

    def __init__(self, xi, offset_ab, belief: ResponseSpec, dt: float, link_s: float = 0.0):
        self.dt = dt
        self.belief = belief
        dead = tuple(float(d) + link_s for d in belief.dead_time_s)
        effective = np.asarray(dead) + np.asarray(belief.lag_s)
        self.delay_steps = np.rint(effective / dt).astype(int)  # per axis
        self.max_steps = int(self.delay_steps.max())
        self._model = DisturbedPlant(xi, offset_ab)  # the NMPC's own model
        self._loop_spec = ResponseSpec(dead, belief.lag_s)  # no limits: what we know
        self.reset()

    @property
    def active(self) -> bool:
        return self.max_steps > 0 or any(self.belief.lag_s)

    @property
    def horizon_shift_s(self) -> float:
        return self.max_steps * self.dt

    def reset(self) -> None:
        self._sent: collections.deque = collections.deque(maxlen=max(self.max_steps, 1) + 1)
        self._loop = VelocityLoop(self._loop_spec)

    def record_sent(self, t: float, mu: np.ndarray) -> None:
        mu = np.asarray(mu, float).copy()
        self._sent.append(mu)
        self._loop.push(t, mu)

    def applied(self, t_now: float) -> np.ndarray:
        """Mean command acting over [t_now - dt, t_now] per axis, after dead time and lag."""
        samples = 4
        h = self.dt / samples
        acc = np.zeros(4)
        for j in range(samples):
            acc += self._loop.effective(t_now - self.dt + (j + 0.5) * h, h)
        return acc / samples

    def acting_input(self, j: int, planned: np.ndarray | None) -> np.ndarray:
        """Command acting during step j ahead (0 = now), per axis: already sent, or planned."""
        out = np.zeros(4)
        for axis, n in enumerate(self.delay_steps):
            back = n - j  # how many steps ago it was sent
            if back >= 1:
                out[axis] = self._sent[-back][axis] if back <= len(self._sent) else 0.0
            elif planned is not None:
                out[axis] = planned[min(1 - back, len(planned) - 1), axis]
            elif self._sent:
                out[axis] = self._sent[-1][axis]
        return out

    def predict(self, x: np.ndarray, t: float, d_pred, planned: np.ndarray | None) -> np.ndarray:
        """State at t + max_steps*dt under the commands already sent (RK4, the NMPC's model), from
        the state x at t; d_pred: the disturbance held (a 4-vector) or as a function of time."""
        disturbance = d_pred if callable(d_pred) else (lambda _t: d_pred)
        for j in range(self.max_steps):
            x = self._model.step(x, self.acting_input(j, planned), t + j * self.dt, self.dt, disturbance, substeps=1)
        return x


def observer_gain(K_o, belief: ResponseSpec, delay_margin: float) -> np.ndarray:
    """K_o capped per axis at delay_margin / (dead time + lag) of the autopilot's response (not
    the link's measured round trip): what of that response the model gets wrong (its lag, its
    dead time known to tens of ms) closes a loop through the observer, and a first-order loop
    around a dead time keeps its phase margin only for a crossover below about 1/tau."""
    K_o = np.asarray(K_o, float)
    dead = np.asarray(belief.dead_time_s) + np.asarray(belief.lag_s)
    return np.where(dead > 0, np.minimum(K_o, delay_margin / np.maximum(dead, 1e-9)), K_o)


def belief_of(vehicle, config) -> ResponseSpec:
    """What the controller believes of the autopilot: [controller.prediction], else the vehicle's."""
    return config.prediction if config.prediction is not None else vehicle.response


def command_rate_limit(vehicle_xi, response: ResponseSpec, explicit) -> np.ndarray:
    """|d mu/dt| bound per axis: explicit if given, else what the autopilot's acceleration
    limit can follow (velocity ~ mu / C_ii at steady state, so mu_rate = a_max * C_ii)."""
    if explicit is not None:
        return np.asarray(explicit, float)
    c_diag = np.abs(np.asarray([vehicle_xi[9], vehicle_xi[13], vehicle_xi[15], vehicle_xi[18]], float))
    return np.asarray(response.accel_max, float) * c_diag
