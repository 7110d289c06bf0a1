"""CLIMB: from where the vehicle is to the scenario's start eta0, then the scenario begins.

Straight up to the take-off height (at least the safe altitude), across at that height, then
to the start, with a bounded P velocity law plus the momentum observer's estimate
(controllers/approach.py). The start counts as reached when the vehicle has been within the
tolerances, slow, for `start_dwell_s`; after `start_timeout_s` it starts anyway within 1 m,
otherwise the flight stops in a hold.
"""

from __future__ import annotations

import numpy as np

from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase, PhaseStep
from offboard.frames import wrap_pi


class Climb(PhaseStep):
    def __init__(self, seq, output, approach, settings, clock, log, track):
        self.seq = seq
        self.output = output
        self.approach = approach
        self.s = settings
        self.clock = clock
        self.log = log
        self.track = track  # begins the scenario at the start
        self._origin = None  # where the climb began
        self._over_start = False
        self._at_start_since = None

    def enter(self) -> None:
        self._origin = None
        self._over_start = False
        self.log.progress_from(self.clock.now() + 1.0)
        self.approach.reset()
        self._at_start_since = None

    def target(self, eta) -> np.ndarray:
        """Straight up to the take-off height, across at max(take-off height, start height), then
        to the start: a low start is reached from above, the descent limited by the floor."""
        s = self.s
        start = np.asarray(s.start_eta, float)
        if not self.seq.takeoff_alt_reached:
            o = self._origin
            return np.array([o[0], o[1], s.takeoff_alt_m, o[3]])
        if not self._over_start and np.linalg.norm(start[:2] - eta[:2]) <= 2 * s.start_tolerance_m:
            self._over_start = True
        if self._over_start:
            return start
        return np.array([start[0], start[1], max(s.takeoff_alt_m, start[2]), start[3]])

    def step(self, now_s, state, fresh):
        s = self.s
        seq = self.seq
        if not fresh:
            return self.output.send(np.zeros(4), state), None
        eta, nu = state.eta, state.nu
        if self._origin is None:
            self._origin = eta.copy()
        start = np.asarray(s.start_eta, float)
        if not seq.takeoff_alt_reached and eta[2] >= s.takeoff_alt_m - s.start_tolerance_m:
            seq.takeoff_alt_reached = True
        target = self.target(eta)
        airborne = eta[2] > 0.3
        mu = self.approach.step(eta, nu, target, self.output.last_mu, estimate=airborne)
        while self.approach.events:
            self.log(self.approach.events.pop(0))
        if not airborne:
            mu[[0, 1, 3]] = 0.0  # straight up off the ground
        ms = seq.command(mu, state, float(self.approach.observer.d_hat[2]) if airborne else 0.0)
        if seq.phase is not Phase.CLIMB:
            return ms, None
        self.log.progress(
            now_s,
            f"climb: at {np.round(eta, 2).tolist()} nu {np.round(nu, 2).tolist()}, "
            f"target {np.round(target, 2).tolist()}, command {np.round(self.output.last_mu, 2).tolist()}",
        )
        near = (
            seq.takeoff_alt_reached
            and np.linalg.norm(start[:3] - eta[:3]) <= s.start_tolerance_m
            and abs(wrap_pi(start[3] - eta[3])) <= s.start_tolerance_rad
            and np.linalg.norm(nu[:3]) <= s.start_speed_m_s
        )
        if near:
            self._at_start_since = self._at_start_since if self._at_start_since is not None else now_s
            if now_s - self._at_start_since >= s.start_dwell_s:
                self.track.begin(now_s)
        else:
            self._at_start_since = None
        if seq.phase is Phase.CLIMB and now_s - seq.phase_t0 > s.start_timeout_s:
            dist = float(np.linalg.norm(start[:3] - eta[:3]))
            if dist <= 1.0:
                self.log(
                    f"warning: start not settled within {s.start_timeout_s:g} s ({dist:.2f} m off); "
                    "starting the scenario anyway"
                )
                self.track.begin(now_s)
            else:
                seq.stop(
                    StopReason.REFUSED,
                    f"could not reach the start {start.tolist()} within {s.start_timeout_s:g} s ({dist:.2f} m off)",
                    hold=True,
                )
        return ms, None
