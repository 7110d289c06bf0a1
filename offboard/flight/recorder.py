"""What a flight leaves behind: the trace rows, the per-period figures and the telemetry samples.

    Recorder(settings, controller, sink, stats, log)
      .record(in_track, missed, work_ms, send_ms, compute_ms, stale, sent_age_s)   once a period
      .append(t_s, state, step, step_ms)   a TRACK row
      .publish(fields)                     a telemetry sample from fields() (flight/sample.py's step_sample)
      .close() -> Trace                    once the loop is done
      .timing() -> dict                    the `timing` block of results.json

None of them may end a flight: a trace spool that cannot be written (full disk) is warned about
once and the rows are kept in memory; a sink that fails is warned about and publishing stops.
With the NullSink (telemetry off) no sample is built at all.
"""

from __future__ import annotations

from offboard.experiment.trace import Trace
from offboard.flight.sample import step_sample
from offboard.telemetry.sink import NullSink


class Recorder:
    def __init__(self, settings, controller: str, sink, stats, log):
        self.s = settings
        self.controller = controller
        self.sink = sink
        self.stats = stats
        self._log = log
        self.trace = Trace(controller, settings.period_s, spool=settings.trace_spool)
        self.publishing = not isinstance(sink, NullSink)
        self._seq = 0
        self._spool_warned = False

    def record(self, in_track, missed, work_ms, send_ms, compute_ms, stale, sent_age_s) -> None:
        self.stats.record(in_track, missed, work_ms, send_ms, compute_ms, stale, sent_age_s)

    def timing(self) -> dict:
        return self.stats.timing()

    def append(self, t_s: float, state, step, step_ms) -> None:
        self.trace.append(t_s, state.eta, state.nu, step, None, step_ms)
        self._check_spool()

    def close(self) -> Trace:
        self.trace.close()  # its writer thread is done: a spool failure it met is known now
        self._check_spool()
        return self.trace

    def _check_spool(self) -> None:
        # the writer thread meets a full disk when it gets a batch, maybe only after the flight
        if self.trace.spool_error is not None and not self._spool_warned:
            self._spool_warned = True
            self._log(
                f"warning: cannot write the trace to disk ({self.trace.spool_error}); "
                "the flight goes on, rows kept in memory"
            )

    def publish(self, fields) -> None:
        """`fields()` -> step_sample's per-period keywords (t_s, state, step, mu_sent, loop_ms,
        age_s, status, mode, armed); called only while publishing, inside the guard."""
        if not self.publishing:
            return
        try:
            sample = step_sample(
                vehicle_id=self.s.vehicle_id,
                seq=self._seq,
                start_eta=self.s.start_eta,
                controller=self.controller,
                **fields(),
            )
            self._seq += 1
            self.sink.publish(sample)
        except Exception as exc:  # noqa: BLE001 - telemetry is never worth the vehicle
            self.publishing = False
            self._log(f"warning: telemetry publishing failed ({type(exc).__name__}: {exc}); flying on without it")
