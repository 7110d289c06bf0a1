"""Where setpoints leave the companion: clamped, kept above the floor and inside the geofence,
made finite, converted to the autopilot's frame at the boundary and sent.

    Output(session, clock, mu_max, damping_z, safety, log)
      .send(mu, state)               -> send time in ms; zero velocity and holds go out this way too
      .command(mu, state, d_hat_z)   -> (send time in ms, fence breach or None): a flight command
      .touched      a setpoint or a command that changes the vehicle went out
      .last_mu      what was sent last (body FLU: m/s, rad/s)
      .sent_age_s   this period: the age of the state the setpoint was computed from, when it left
      .held_back    set by the loop: -> True while nothing may leave (the period itself stalled, gap.py)

PX4 takes the command in the body frame (MAV_FRAME_BODY_NED); ArduPilot in the local frame, for
which the vehicle's yaw is needed: without a finite state only zero velocity goes out.
"""

from __future__ import annotations

import math
import time

import numpy as np

from offboard.frames import setpoint_body_ned_from_mu, setpoint_local_ned_from_mu
from offboard.link.session import Autopilot


class Output:
    def __init__(self, session, clock, mu_max, damping_z: float, safety, log, perf=time.perf_counter):
        self.session = session
        self.clock = clock
        self.mu_max = np.asarray(mu_max, float)
        self.damping_z = damping_z  # xi16: the vertical damping the floor's steady-state velocity uses
        self.safety = safety
        self._log = log
        self.perf = perf
        self.touched = False
        self.last_mu = np.zeros(4)
        self.sent_age_s = math.inf
        self._nonfinite_warned = False
        self.held_back = lambda: False

    def new_period(self) -> None:
        self.sent_age_s = math.inf

    def mark_touched(self) -> None:
        """A command that changes the vehicle (mode, arm) is going out."""
        self.touched = True

    def command(self, mu, state, d_hat_z: float = 0.0) -> tuple[float, str | None]:
        """A flight command: clamped, kept above the floor and inside the geofence, then sent.
        `d_hat_z`: the vertical disturbance the controller cancels (the floor judges the motion the
        command makes, not its sign). A command the fence refuses is replaced by zero velocity
        and the breach returned: the caller ends the flight in a hold."""
        mu = np.asarray(mu, float)
        mu = np.clip(np.where(np.isfinite(mu), mu, 0.0), -self.mu_max, self.mu_max)
        mu = self.safety.clamp_floor(mu, state.eta, d_hat_z, self.damping_z, float(state.nu[2]))
        mu = np.clip(mu, -self.mu_max, self.mu_max)
        breach = self.safety.fence_breach(mu, state.eta, state.nu)
        if breach is not None:
            return self.send(np.zeros(4), state), breach
        return self.send(mu, state), None

    def send(self, mu, state) -> float:
        """Clamp, refuse non-finite, convert at the boundary and send; -> send time in ms."""
        t0 = self.perf()
        if self.held_back():
            return 0.0  # computed before a stall: the vehicle may have failed over since
        mu = np.asarray(mu, float)
        if not np.all(np.isfinite(mu)):
            if not self._nonfinite_warned:
                self._log(f"error: non-finite command {mu.tolist()} replaced by zero velocity")
                self._nonfinite_warned = True
            mu = np.zeros(4)
        mu = np.clip(mu, -self.mu_max, self.mu_max)
        if self.session.autopilot is Autopilot.PX4:
            sp = setpoint_body_ned_from_mu(mu)
        else:
            psi = state.eta[3] if state is not None and state.finite else None
            if psi is None:
                mu = np.zeros(4)
                psi = 0.0
            sp = setpoint_local_ned_from_mu(mu, psi)
        self.touched = True
        self.session.send_setpoint(sp)
        self.sent_age_s = self.clock.now() - state.t_s if state is not None else math.inf
        self.last_mu = mu
        return (self.perf() - t0) * 1e3
