"""ZenohSink: publishes each control step on Zenoh without ever making the loop wait.

    loop --publish(sample)--> bounded deque (drop oldest, counted) --> publisher thread
                                                                       --> 7 zenoh publishers

`publish()` only appends under a lock the publisher thread holds for a pop; encoding
and every zenoh call happen on the thread. Zenoh publishers use CongestionControl.DROP,
so a slow network drops in zenoh instead of blocking the thread. If the session cannot
be opened (bad endpoint, port in use) the sink warns once and counts every step it could
not publish; the controller flies on.

Also declared: a liveliness token `<prefix>/<id>/alive` and a queryable `<prefix>/<id>/config`
answering the running configuration and publisher status (parameter `what=all|config|status`).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from typing import Callable

from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, open_session
from offboard.telemetry.sink import StepSample

log = logging.getLogger(__name__)

QUERY_PARAMETERS = {"what": ("all", "config", "status")}


class QueryError(ValueError):
    """A config query this controller cannot answer (unknown parameter or value)."""


def answer_config_query(parameters: dict[str, str], running: dict, status: dict) -> dict:
    """The reply to a config query; raises QueryError on bad input (sent back as reply_err)."""
    unknown = sorted(set(parameters) - set(QUERY_PARAMETERS) - {"_anyke"})
    if unknown:
        raise QueryError(f"unknown query parameter(s) {unknown}; known: {sorted(QUERY_PARAMETERS)}")
    what = parameters.get("what", "all") or "all"
    if what not in QUERY_PARAMETERS["what"]:
        raise QueryError(f"what={what!r}: choose from {', '.join(QUERY_PARAMETERS['what'])}")
    reply: dict = {"schema_version": schema.SCHEMA_VERSION}
    if what in ("all", "config"):
        reply["config"] = running
    if what in ("all", "status"):
        reply["status"] = status
    return reply


class ZenohSink:
    """TelemetrySink over Zenoh. Constructing does no I/O; call open() (or use `with`)."""

    def __init__(self, vehicle_id: str, options: ZenohOptions | None = None, *,
                 prefix: str = schema.DEFAULT_PREFIX, queue_size: int = 64, running_config: dict | None = None,
                 session_factory: Callable[[], object] | None = None, wall_clock: Callable[[], float] = time.time):
        self.vehicle_id = schema.check_vehicle_id(vehicle_id)
        self.prefix = schema.check_prefix(prefix)
        if queue_size < 1:
            raise ValueError("queue_size must be >= 1")
        self._options = options or ZenohOptions()
        self._factory = session_factory or (lambda: open_session(self._options))
        self._clock = wall_clock
        self._running = dict(running_config or {})
        self._queue: collections.deque[StepSample] = collections.deque()
        self._maxlen = queue_size
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._session = None
        self._publishers: dict[str, object] = {}
        self._token = None
        self._queryable = None
        self._last: StepSample | None = None
        self._warned = False
        self.unavailable: str | None = None
        # counters (ints; written under the lock or by the single publisher thread)
        self.queued = 0
        self.dropped_queue_full = 0
        self.published = 0
        self.publish_failed = 0

    # -- lifecycle -------------------------------------------------------------------
    def open(self) -> "ZenohSink":
        try:
            self._session = self._factory()
            self._declare()
        except (ZenohSetupError, Exception) as exc:   # telemetry must never stop a flight
            self.unavailable = str(exc)
            self._warn(f"telemetry off: {exc}")
            self._close_session()
        self._thread = threading.Thread(target=self._drain, name=f"telemetry-{self.vehicle_id}", daemon=True)
        self._thread.start()
        return self

    def _declare(self) -> None:
        import zenoh

        s = self._session
        for topic in schema.CONTROLLER_TOPICS:
            enc = zenoh.Encoding.APPLICATION_JSON.with_schema(schema.encoding_schema(topic))
            self._publishers[topic] = s.declare_publisher(
                schema.key(self.prefix, self.vehicle_id, topic), encoding=enc,
                congestion_control=zenoh.CongestionControl.DROP)
        self._token = s.liveliness().declare_token(schema.key(self.prefix, self.vehicle_id, schema.ALIVE))
        self._queryable = s.declare_queryable(schema.key(self.prefix, self.vehicle_id, schema.CONFIG),
                                              self._on_query)

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_session()
        log.info("telemetry %s: %s", self.vehicle_id, self.summary())

    def _close_session(self) -> None:
        for obj in (self._queryable, self._token, *self._publishers.values()):
            try:
                if obj is not None:
                    obj.undeclare()
            except Exception:
                pass
        self._publishers, self._token, self._queryable = {}, None, None
        if self._session is not None:
            try:
                self._session.close()
            except Exception:
                pass
            self._session = None

    @property
    def session(self):
        """The open zenoh session (None when telemetry is unavailable): others may subscribe on it."""
        return self._session

    def __enter__(self) -> "ZenohSink":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the loop's side ---------------------------------------------------------------
    def publish(self, sample: StepSample) -> None:
        """Hand one step over; O(1), never waits on the network (drops the oldest when full)."""
        with self._cond:
            if len(self._queue) >= self._maxlen:
                self._queue.popleft()
                self.dropped_queue_full += 1
            self._queue.append(sample)
            self.queued += 1
            self._cond.notify()

    # -- the publisher thread ------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stop:
                    self._cond.wait(timeout=0.5)
                if not self._queue and self._stop:
                    return
                sample = self._queue.popleft()
            self._send(sample)

    def _send(self, sample: StepSample) -> None:
        self._last = sample
        if not self._publishers:
            self.publish_failed += 1
            return
        try:
            payloads = schema.encode_step(sample, self._clock(), self.counters())
            for topic, payload in payloads.items():
                self._publishers[topic].put(schema.dumps(payload))
            self.published += 1
        except Exception as exc:
            self.publish_failed += 1
            self._warn(f"telemetry publish failed ({exc}); counting further failures")

    def _warn(self, message: str) -> None:
        if not self._warned:
            self._warned = True
            log.warning("%s [%s]", message, self.vehicle_id)

    # -- status ------------------------------------------------------------------------
    def counters(self) -> dict:
        return {"queued": self.queued, "published": self.published, "dropped_queue_full": self.dropped_queue_full,
                "publish_failed": self.publish_failed, "queue_depth": len(self._queue),
                "queue_size": self._maxlen, "available": self.unavailable is None}

    def status(self) -> dict:
        last = self._last
        out = {"vehicle_id": self.vehicle_id, "publisher": self.counters(), "unavailable": self.unavailable}
        if last is not None:
            out.update(seq=last.seq, t_s=last.t_s, controller=last.controller, solver_status=last.status,
                       link=last.link, fallback=last.fallback)
        return out

    def summary(self) -> str:
        c = self.counters()
        text = (f"{c['published']}/{c['queued']} steps published, {c['dropped_queue_full']} dropped (queue full), "
                f"{c['publish_failed']} not published")
        return text + (f" (zenoh unavailable: {self.unavailable})" if self.unavailable else "")

    def _on_query(self, query) -> None:
        try:
            params = dict(query.parameters) if query.parameters else {}
            reply = answer_config_query(params, self._running, self.status())
            query.reply(schema.key(self.prefix, self.vehicle_id, schema.CONFIG), schema.dumps(reply),
                        encoding=_json_encoding("config"))
        except QueryError as exc:
            query.reply_err(schema.dumps({"error": str(exc)}), encoding=_json_encoding("error"))
        except Exception as exc:   # never let a query kill the zenoh callback thread
            log.debug("config query failed: %r", exc)
            try:
                query.reply_err(schema.dumps({"error": f"internal: {exc}"}))
            except Exception:
                pass


def _json_encoding(topic: str):
    import zenoh
    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema.encoding_schema(topic))
