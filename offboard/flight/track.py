"""TRACK: the scenario flown by the control stack, scenario time t = 0 when the start was reached.

Every fresh period the stack is stepped on the state (with its age: since it arrived, plus its
trip over the link) and its command goes out through the safety limits; while telemetry is
stale, zero velocity goes out, the stack is told so (its dead-time predictor counts it) and the
row records what was sent. A simulated vehicle is told the scenario clock at t = 0 and then
about once a second. After `duration_s` the flight stops in a hold.

With `live` (flight/live.py, `offboard run --live`) the stack's reference is the live one: each
period first hands the inbox's commands to it, and a land request ends the flight in the
landing hand-back. The stack is reset once, at the start, never between inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase, PhaseStep


@dataclass(frozen=True)
class SentStep:
    """A TRACK row when the controller was not asked (stale telemetry): what was sent."""

    mu: np.ndarray
    mu_nmpc: np.ndarray
    mu_adaptive: np.ndarray
    d_hat_observer: np.ndarray
    d_hat_adaptive: np.ndarray
    eta_ref: np.ndarray
    solve_ms: float = 0.0
    iterations: int = 0
    ok: bool = True
    fallback: str = "stale_telemetry"


class Track(PhaseStep):
    def __init__(self, seq, session, stack, output, recorder, settings, log, live=None):
        self.seq = seq
        self.session = session
        self.stack = stack
        self.output = output
        self.recorder = recorder
        self.s = settings
        self.log = log
        self.controller = stack.kind.value
        self.live = live  # LiveControl, or None: the scenario's reference
        self.last_step = None  # the stack's last ControlStep (telemetry shows it)
        self._next_scenario_time_s = math.inf

    def begin(self, now_s: float) -> None:
        """At the start: scenario t = 0 now, the stack reset, TRACK entered."""
        self.seq.t_start = now_s
        self._announce_scenario_time(0.0)
        self.stack.reset()
        self.stack.notify_sent(self.output.last_mu)
        what = "live input" if self.live is not None else "the scenario"
        self.log(f"at the start; flying {what} for {self.s.duration_s:g} s with {self.controller}")
        self.seq.enter(Phase.TRACK)
        if self.live is not None:
            self.live.begin(0.0)

    def _announce_scenario_time(self, t_s: float) -> None:
        """Tell a simulated vehicle the scenario clock (t = 0 now, then ~1 Hz against loss)."""
        self.session.send_scenario_time(t_s)
        self._next_scenario_time_s = math.floor(t_s) + 1.0

    def state_age_s(self, now_s: float, state) -> float:
        """How long before now the state was true: from the autopilot's stamp, or since it arrived
        plus its trip over the link."""
        trip = 0.0 if state.stamped else self.s.telemetry_latency_s
        return max(0.0, state.age_s(now_s)) + trip

    def step(self, now_s, state, fresh):
        seq = self.seq
        output = self.output
        t = now_s - seq.t_start
        if t >= self._next_scenario_time_s:
            self._announce_scenario_time(t)
        if t >= self.s.duration_s:
            self.log(f"scenario done after {t:.1f} s")
            seq.stop(StopReason.COMPLETED, f"flew {self.s.duration_s:g} s of the scenario", hold=True)
            return output.send(np.zeros(4), state), None
        if self.live is not None and state is not None and state.finite and self.live.period(t, state.eta):
            seq.handback.land = True  # the hand-back of --land: LAND mode, then wait for the disarm
            seq.stop(StopReason.COMPLETED, f"landing on request after {t:.1f} s live", hold=True)
            return output.send(np.zeros(4), state), None
        if not fresh:
            ms = output.send(np.zeros(4), state)
            self.stack.notify_sent(output.last_mu, t)  # the dead-time predictor counts it
            if state is not None and state.finite:
                ref = self.stack.reference.sample(t - self.state_age_s(now_s, state))
                z4 = np.zeros(4)
                self.recorder.append(t, state, SentStep(output.last_mu, z4, z4, z4, z4, ref.eta), 0.0)
            return ms, None
        out = self.stack.step(t, state.eta, state.nu, self.state_age_s(now_s, state))
        ms = seq.command(out.mu, state, float(out.d_hat_observer[2] + out.d_hat_adaptive[2]))
        if not np.array_equal(output.last_mu, out.mu):
            self.stack.notify_sent(output.last_mu)
        self.recorder.append(t, state, replace(out, mu=output.last_mu.copy()), out.compute_ms)
        self.last_step = out
        return ms, out.compute_ms
