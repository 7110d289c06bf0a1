"""After an exception in a period: the vehicle is told to hold at once, then only a minimal
hold cycle runs (read, zero velocity, settle the hand-back) until the hold shows.

    FaultRecovery(session, settings, seq, output, log, max_faults=5)
      .on_exception(exc)    call inside the `except`: logs the traceback, zero velocity, hold request
      .degraded             True once an exception was met: the loop runs minimal_cycle() instead
      .minimal_cycle()      -> (telemetry age s, send ms, compute ms, stale?) of one period

The first exception names the flight's reason (StopReason.INTERNAL_ERROR, replacing an orderly
stop under way); after `max_faults` the loop gives up and leaves the vehicle to its failsafe.
"""

from __future__ import annotations

import math
import traceback

import numpy as np

from offboard.flight.result import StopReason
from offboard.flight.sequence import Phase


class FaultRecovery:
    def __init__(self, session, settings, seq, output, log, max_faults: int = 5):
        self.session = session
        self.s = settings
        self.seq = seq
        self.output = output
        self.log = log
        self.max_faults = max_faults
        self.faults = 0
        self.degraded = False

    def on_exception(self, exc: BaseException) -> None:
        seq = self.seq
        self.faults += 1
        where = seq.phase.value
        if seq.reason is None or self.faults == 1:
            seq.reason = StopReason.INTERNAL_ERROR
            seq.message = (
                f"internal error in the {where} phase: {type(exc).__name__}: {exc}; the vehicle was told to hold"
            )
        self.log(f"error: {type(exc).__name__} in the {where} phase: {exc}")
        for line in traceback.format_exc().rstrip().splitlines():
            self.log("  " + line)
        if self.faults > self.max_faults or seq.phase is Phase.DONE:
            self.log("error: giving up after repeated faults; the vehicle is left to its own failsafe")
            seq.enter(Phase.DONE)
            return
        if self.degraded:
            return  # the hold request is already out; keep settling it
        self.degraded = True
        try:
            if not (self.output.touched and self.session.armed):
                self.log("the vehicle was not engaged: nothing to hold")
                seq.enter(Phase.DONE)
                return
            self.output.send(np.zeros(4), self.session.vehicle_state())
            seq.request_hold()
        except Exception as again:  # noqa: BLE001 - the hold request itself failed
            self.faults += 1
            seq.phase = Phase.HOLD  # held without entering: the hand-back retries on its own
            seq.handback.retry_at(seq.clock.now() + 0.5)
            self.log(
                f"error: could not request the hold ({type(again).__name__}: {again}); "
                "streaming zero velocity while retrying"
            )

    def minimal_cycle(self):
        """Read, zero velocity, settle the hold request; nothing else runs."""
        self.session.update()
        now = self.seq.clock.now()
        state = self.session.vehicle_state()
        if self.session.heartbeat_age_s(now) > self.s.heartbeat_timeout_s:
            self.log("error: vehicle heartbeat lost while holding after the error")
            self.seq.enter(Phase.DONE)
            return math.inf, 0.0, None, True
        ms = self.output.send(np.zeros(4), state) if not self.s.land else 0.0
        self.seq.settle_hold(now)
        return math.inf, ms, None, True
