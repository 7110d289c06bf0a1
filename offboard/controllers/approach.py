"""Getting to the scenario's start: a bounded P velocity law made disturbance-proof.

The desired body velocity is a P law on the pose error, bounded in speed and yaw rate;
the command that gives that velocity on the model is its steady state C(nu_d) nu_d, minus
the momentum observer's estimate d_hat (section VI), so a constant push (the SITL plant
applies the scenario's disturbance from lift-off) leaves no offset. A plain P law
would hover away from the start by the disturbance over its gain.

The vehicle file may not declare the autopilot's dead time, or not be its model at all; then
the observer at the NMPC's gain can drive this law from bound to bound. So the commands are
watched for that bang-bang (the limit-cycle guard's bound-to-bound tests, controllers/guard.py)
and on it the observer is slowed to `slow_gain_1_s`: getting to the start is not time-critical,
and a slower observer keeps the loop through the unmodelled dead time stable, while the default
gain is kept where it works (it rejects the disturbance faster, leaving a smaller offset).
"""

from __future__ import annotations

import numpy as np

from flightspec.autopilot import ResponseSpec
from offboard.controllers.delay import DelayCompensator, observer_gain
from offboard.controllers.guard import AXES, BANG_BANG_ONLY, LimitCycleGuard, tracking_error
from offboard.estimators import MomentumObserver
from offboard.frames import vel_world_enu_to_body_flu_m_s, wrap_pi
from offboard.model.forms import coriolis_C


class ApproachLaw:
    def __init__(
        self,
        xi,
        offset_ab,
        K_o,
        dt: float,
        mu_max,
        kp_1_s: float = 0.8,
        speed_max_m_s: float = 1.0,
        yaw_rate_max_rad_s: float = 0.8,
        belief: ResponseSpec | None = None,
        delay_margin: float = 1.0,
        link_s: float = 0.0,
        slow_gain_1_s: float = 1.0,
    ):
        self.xi = np.asarray(xi, float)
        self.offset_ab = tuple(offset_ab)
        belief = belief if belief is not None else ResponseSpec()
        # behind an autopilot with dead time: the observer balances the command that acted,
        # its bandwidth and the P gain stay below what the dead time allows; a link's measured
        # round trip (link_s) delays the command too, but is known: it only slows the P gain
        self.delay = DelayCompensator(xi, offset_ab, belief, dt, link_s)
        self.dt = dt
        self._t = 0.0
        if self.delay.active:  # no prediction here, unlike the NMPC: a slower P loop
            kp_1_s = min(kp_1_s, 0.25 / max(self.delay.horizon_shift_s, dt))
        self.observer = MomentumObserver(xi, offset_ab, observer_gain(K_o, belief, delay_margin), dt)
        self.slow_gain_1_s = slow_gain_1_s
        self.guard = LimitCycleGuard(dt, mu_max, BANG_BANG_ONLY, can_drop_estimates=False)
        self.events: list[str] = []  # what the watch did, for the flight log
        self.mu_max = np.asarray(mu_max, float)
        self.kp = kp_1_s
        self.speed_max = speed_max_m_s
        self.yaw_rate_max = yaw_rate_max_rad_s

    def reset(self) -> None:
        self.observer.reset()
        self.delay.reset()
        self.guard.reset()
        self._t = 0.0

    def desired_nu(self, eta, target) -> np.ndarray:
        """Bounded P law: world position error -> body FLU velocity, heading error -> yaw rate."""
        eta = np.asarray(eta, float)
        v_world = self.kp * (np.asarray(target[:3], float) - eta[:3])
        speed = np.linalg.norm(v_world)
        if speed > self.speed_max:
            v_world *= self.speed_max / speed
        yaw_rate = np.clip(self.kp * wrap_pi(target[3] - eta[3]), -self.yaw_rate_max, self.yaw_rate_max)
        return np.append(vel_world_enu_to_body_flu_m_s(v_world, eta[3]), yaw_rate)

    def step(self, eta, nu, target, mu_applied, estimate: bool = True) -> np.ndarray:
        """-> command mu (FLU, clamped). `mu_applied`: what was sent last period.
        estimate=False (on the ground) resets the observer: ground contact is not a disturbance."""
        if self.delay.active:
            self.delay.record_sent(self._t - self.dt, mu_applied)
            mu_applied = self.delay.applied(self._t)
        self._t += self.dt
        if estimate:
            d_hat = self.observer.step(nu, mu_applied)
        else:
            self.observer.reset()
            d_hat = np.zeros(4)
        nu_d = self.desired_nu(eta, target)
        mu = coriolis_C(self.xi, nu_d, self.offset_ab) @ nu_d - d_hat
        mu = np.clip(np.nan_to_num(mu), -self.mu_max, self.mu_max)
        if estimate:
            self._watch(eta, target, mu)
        return mu

    def _watch(self, eta, target, mu) -> None:
        verdict = self.guard.update(self._t, mu, tracking_error(target, eta))
        if verdict.message and np.any(self.observer.K_o > self.slow_gain_1_s):
            axes = ", ".join(a for a, c in zip(AXES, verdict.cycling) if c)
            self.observer.retune(np.minimum(self.observer.K_o, self.slow_gain_1_s))
            self.observer.reset()  # what it estimated came from the cycle: it starts afresh
            self.events.append(
                f"approach: commands from bound to bound on {axes} at t = {self._t:.1f} s: "
                f"observer restarted at {self.slow_gain_1_s:g} rad/s"
            )
