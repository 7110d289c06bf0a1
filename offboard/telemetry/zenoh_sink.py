"""ZenohSink: publishes each control step on Zenoh without ever making the loop wait.

    loop --publish(sample)--> bounded deque (drop oldest, counted) --> publisher thread
                                                                       --> 7 zenoh publishers

The queue and thread are ThreadedSink's (offboard/telemetry/threaded.py); encoding and
every zenoh call happen on the thread. Zenoh publishers use CongestionControl.DROP,
so a slow network drops in zenoh instead of blocking the thread. If the session cannot
be opened (bad endpoint, port in use) the sink warns once and counts every step it could
not publish; the controller flies on.

Whether anyone listened is counted too: `delivered` is the number of steps published while
the state publisher had a matching subscriber (zenoh's matching status, which a router's
subscribers count for); a flight whose every step went out with no match says so in its summary
("no subscriber was ever reached") instead of "N/N steps published".

Also declared: a liveliness token `<prefix>/<id>/alive` and a queryable `<prefix>/<id>/config`
answering the running configuration and publisher status (parameter `what=all|config|status`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, open_session
from offboard.telemetry.sink import StepSample
from offboard.telemetry.threaded import ThreadedSink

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


class ZenohSink(ThreadedSink):
    """TelemetrySink over Zenoh. Constructing does no I/O; call open() (or use `with`)."""

    transport = "telemetry"

    def __init__(
        self,
        vehicle_id: str,
        options: ZenohOptions | None = None,
        *,
        prefix: str = schema.DEFAULT_PREFIX,
        queue_size: int = 64,
        running_config: dict | None = None,
        session_factory: Callable[[], object] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ):
        self.vehicle_id = schema.check_vehicle_id(vehicle_id)
        self.prefix = schema.check_prefix(prefix)
        super().__init__(self.vehicle_id, queue_size)
        self._options = options or ZenohOptions()
        self._factory = session_factory or (lambda: open_session(self._options))
        self._owns_session = True  # False: the session is another sink's; it closes it
        self._clock = wall_clock
        self._running = dict(running_config or {})
        self._session = None
        self._publishers: dict[str, object] = {}
        self._token = None
        self._queryable = None
        self.delivered = 0  # steps published while a subscriber matched
        self.peers_seen = 0  # most zenoh peers + routers connected at once

    # -- transport -------------------------------------------------------------------
    def _start(self) -> None:
        self._session = self._factory()
        self._declare()

    def _ready(self) -> bool:
        return bool(self._publishers)

    def _stop_transport(self) -> None:
        self._close_session()

    def _declare(self) -> None:
        import zenoh

        s = self._session
        for topic in schema.CONTROLLER_TOPICS:
            enc = zenoh.Encoding.APPLICATION_JSON.with_schema(schema.encoding_schema(topic))
            self._publishers[topic] = s.declare_publisher(
                schema.key(self.prefix, self.vehicle_id, topic),
                encoding=enc,
                congestion_control=zenoh.CongestionControl.DROP,
            )
        self._token = s.liveliness().declare_token(schema.key(self.prefix, self.vehicle_id, schema.ALIVE))
        self._queryable = s.declare_queryable(schema.key(self.prefix, self.vehicle_id, schema.CONFIG), self._on_query)

    def _close_session(self) -> None:
        for obj in (self._queryable, self._token, *self._publishers.values()):
            try:
                if obj is not None:
                    obj.undeclare()
            except Exception:
                pass
        self._publishers, self._token, self._queryable = {}, None, None
        if self._session is not None and self._owns_session:
            try:
                self._session.close()
            except Exception:
                pass
        self._session = None

    def _emit(self, sample: StepSample) -> None:
        payloads = schema.encode_step(sample, self._clock(), self.counters())
        for topic, payload in payloads.items():
            self._publishers[topic].put(schema.dumps(payload))
        if self._matched():
            self.delivered += 1

    def _matched(self) -> bool:
        try:
            matched = bool(self._publishers[schema.CONTROLLER_TOPICS[0]].matching_status.matching)
            if not matched or not self.peers_seen:
                info = self._session.info
                self.peers_seen = max(self.peers_seen, len(info.peers_zid()) + len(info.routers_zid()))
            return matched
        except Exception:  # a closing session: count the step as not delivered
            return False

    @property
    def session(self):
        """The open zenoh session (None when unavailable), for another sink to share."""
        return self._session

    # -- status ------------------------------------------------------------------------
    def status(self) -> dict:
        last = self._last
        out = {"vehicle_id": self.vehicle_id, "publisher": self.counters(), "unavailable": self.unavailable}
        if last is not None:
            out.update(
                seq=last.seq,
                t_s=last.t_s,
                controller=last.controller,
                solver_status=last.status,
                link=last.link,
                fallback=last.fallback,
            )
        return out

    def counters(self) -> dict:
        out = super().counters()
        out.update(delivered=self.delivered, peers_seen=self.peers_seen)
        return out

    def summary(self) -> str:
        text = super().summary().replace("(telemetry unavailable", "(zenoh unavailable")
        if self.published and not self.delivered:
            who = f"{self.peers_seen} zenoh peer(s)/router(s) reached" if self.peers_seen else "no zenoh peer or router"
            return f"no subscriber was ever reached (published {self.published} steps into nothing; {who}); " + text
        if self.published:
            text += f"; {self.delivered} reached a subscriber"
        return text

    def _on_query(self, query) -> None:
        try:
            params = dict(query.parameters) if query.parameters else {}
            reply = answer_config_query(params, self._running, self.status())
            query.reply(
                schema.key(self.prefix, self.vehicle_id, schema.CONFIG),
                schema.dumps(reply),
                encoding=_json_encoding("config"),
            )
        except QueryError as exc:
            query.reply_err(schema.dumps({"error": str(exc)}), encoding=_json_encoding("error"))
        except Exception as exc:  # never let a query kill the zenoh callback thread
            log.debug("config query failed: %r", exc)
            try:
                query.reply_err(schema.dumps({"error": f"internal: {exc}"}))
            except Exception:
                pass


def _json_encoding(topic: str):
    import zenoh

    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema.encoding_schema(topic))
