"""ThreadedSink: the part every telemetry transport shares, so the control loop never waits.

    loop --publish(sample)--> bounded deque (drop oldest, counted) --> one thread --> _emit(sample)

The queue and its thread are flightspec.drain.DrainQueue (sitl_plant's truth publisher uses the same).
A transport subclasses it
with `_start()` (open sockets/sessions, declare; may raise: the sink then warns once and
counts every step as not published), `_ready()`, `_emit(sample)` (may raise: counted) and
`_stop_transport()`. Used by ZenohSink, Ros2Sink and FoxgloveSink.
"""

from __future__ import annotations

import logging

from flightspec.drain import DrainQueue
from offboard.telemetry.sink import StepSample


class ThreadedSink:
    """Constructing does no I/O; call open() (or use `with`)."""

    transport = "telemetry"

    def __init__(self, name: str, queue_size: int = 64):
        self._name = name
        self._queue = DrainQueue(self._send, queue_size, f"{self.transport}-{name}")
        self._last: StepSample | None = None
        self._warned = False
        self.unavailable: str | None = None
        self.queued = 0
        self.published = 0
        self.publish_failed = 0

    @property
    def dropped_queue_full(self) -> int:
        return self._queue.dropped

    # -- to implement ------------------------------------------------------------------
    def _start(self) -> None:
        raise NotImplementedError

    def _ready(self) -> bool:
        raise NotImplementedError

    def _emit(self, sample: StepSample) -> None:
        raise NotImplementedError

    def _stop_transport(self) -> None:
        raise NotImplementedError

    # -- lifecycle -------------------------------------------------------------------
    def open(self):
        try:
            self._start()
        except Exception as exc:  # telemetry must never stop a flight
            self.unavailable = str(exc)
            self._warn(f"{self.transport} off: {exc}")
            self._stop_transport()
        self._queue.start()
        return self

    def close(self) -> None:
        self._queue.close()
        self._stop_transport()
        self._logger().info("%s %s: %s", self.transport, self._name, self.summary())

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the loop's side ---------------------------------------------------------------
    def publish(self, sample: StepSample) -> None:
        """Hand one step over; O(1), never waits on the network (drops the oldest when full)."""
        self._queue.put(sample)
        self.queued += 1

    # -- the thread ----------------------------------------------------------------------
    def _send(self, sample: StepSample) -> None:
        self._last = sample
        if not self._ready():
            self.publish_failed += 1
            return
        try:
            self._emit(sample)
            self.published += 1
        except Exception as exc:
            self.publish_failed += 1
            self._warn(f"{self.transport} publish failed ({exc}); counting further failures")

    def _logger(self) -> logging.Logger:
        return logging.getLogger(type(self).__module__)

    def _warn(self, message: str) -> None:
        if not self._warned:
            self._warned = True
            self._logger().warning("%s [%s]", message, self._name)

    # -- status ------------------------------------------------------------------------
    def counters(self) -> dict:
        return {
            "queued": self.queued,
            "published": self.published,
            "dropped_queue_full": self.dropped_queue_full,
            "publish_failed": self.publish_failed,
            "queue_depth": len(self._queue),
            "queue_size": self._queue.maxlen,
            "available": self.unavailable is None,
        }

    def summary(self) -> str:
        c = self.counters()
        text = (
            f"{c['published']}/{c['queued']} steps published, {c['dropped_queue_full']} dropped (queue full), "
            f"{c['publish_failed']} not published"
        )
        return text + (f" ({self.transport} unavailable: {self.unavailable})" if self.unavailable else "")
