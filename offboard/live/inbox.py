"""LiveInbox: live commands in over Zenoh, acknowledgements and the live state out.

    <prefix>/<vehicle_id>/cmd/{goal,trajectory,hold,land}   in: JSON (offboard.live.commands.parse_json)
    <prefix>/<vehicle_id>/live/ack                          out: one per command, accepted or refused
    <prefix>/<vehicle_id>/live/state                        out: holding / moving / arrived / landing

Zenoh's callbacks only append the raw payload to a bounded queue (a full queue drops the new
payload and counts it), so a flood of commands never reaches the flight loop's period; the loop
drains the queue with poll() once a period, where parsing happens. A payload that does not parse
is acknowledged as refused right there; the loop acknowledges the rest (accepted, or refused by
validate()). push() lets another front end (ROS 2) feed commands through the same queue.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from offboard.live.commands import (
    KINDS,
    Ack,
    Command,
    LiveState,
    Refusal,
    ack_to_json,
    parse_json,
    seq_of,
    state_body,
)
from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, open_session

log = logging.getLogger(__name__)

CMD = "cmd"
ACK = "live/ack"
STATE = "live/state"


def cmd_key(prefix: str, vehicle_id: str, kind: str) -> str:
    return schema.key(prefix, vehicle_id, f"{CMD}/{kind}")


class LiveInbox:
    """Commands for one vehicle. Constructing does no I/O; open()/close() (or `with`)."""

    def __init__(
        self,
        vehicle_id: str,
        options: ZenohOptions | None = None,
        *,
        prefix: str = schema.DEFAULT_PREFIX,
        queue_size: int = 64,
        session=None,
        session_factory: Callable[[], object] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ):
        self.vehicle_id = schema.check_vehicle_id(vehicle_id)
        self.prefix = schema.check_prefix(prefix)
        self._options = options or ZenohOptions()
        self._shared = session  # another component's session: used, never closed here
        self._factory = session_factory or (lambda: open_session(self._options))
        self._clock = wall_clock
        self._queue: deque = deque()
        self._queue_size = int(queue_size)
        self._lock = threading.Lock()
        self._session = None
        self._owns_session = False
        self._subscriber = None
        self._pub_ack = self._pub_state = None
        self.received = 0
        self.overflow = 0  # payloads dropped because the queue was full
        self.pushed = 0
        self.accepted: dict[str, int] = dict.fromkeys(KINDS, 0)
        self.refused: dict[str, dict[str, int]] = {k: {} for k in KINDS}
        self.state_published = 0
        self.last_state: dict | None = None

    # --- I/O -------------------------------------------------------------------------------------

    def open(self) -> LiveInbox:
        import zenoh

        if self._session is not None:
            return self
        self._owns_session = self._shared is None
        s = self._session = self._shared if self._shared is not None else self._factory()
        self._subscriber = s.declare_subscriber(schema.key(self.prefix, self.vehicle_id, f"{CMD}/*"), self._on_sample)
        drop = zenoh.CongestionControl.DROP
        self._pub_ack = s.declare_publisher(schema.key(self.prefix, self.vehicle_id, ACK), congestion_control=drop)
        self._pub_state = s.declare_publisher(schema.key(self.prefix, self.vehicle_id, STATE), congestion_control=drop)
        return self

    def close(self) -> None:
        for ent in (self._subscriber, self._pub_ack, self._pub_state):
            try:
                if ent is not None:
                    ent.undeclare()
            except Exception as exc:  # a session already closed by its owner
                log.debug("live inbox: undeclare: %s", exc)
        self._subscriber = self._pub_ack = self._pub_state = None
        if self._session is not None and self._owns_session:
            self._session.close()
        self._session = None

    def __enter__(self) -> LiveInbox:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def _on_sample(self, sample) -> None:
        """Zenoh's thread: enqueue only."""
        kind = str(sample.key_expr).rsplit("/", 1)[-1]
        self._enqueue(("raw", kind, sample.payload.to_bytes()))

    def _enqueue(self, item) -> bool:
        with self._lock:
            if len(self._queue) >= self._queue_size:
                self.overflow += 1
                return False
            self._queue.append(item)
            if item[0] == "raw":
                self.received += 1
            else:
                self.pushed += 1
            return True

    # --- the flight loop's side ------------------------------------------------------------------

    def push(self, item: Command | Refusal) -> bool:
        """A command (or a refusal) from another front end, e.g. ROS 2; thread-safe, never blocks.
        False: the queue was full (counted in `overflow`)."""
        return self._enqueue(("pushed", item))

    def poll(self) -> list[Command | Refusal]:
        """Everything queued since the last poll, in arrival order. Payloads that do not parse come
        back as Refusal and are already acknowledged; commands are the caller's to acknowledge."""
        with self._lock:
            items = list(self._queue)
            self._queue.clear()
        out: list[Command | Refusal] = []
        for item in items:
            if item[0] == "pushed":
                if isinstance(item[1], Refusal):
                    self._count_refused("pushed", item[1].kind)
                out.append(item[1])
                continue
            _, kind, raw = item
            got = parse_json(kind, raw, self.vehicle_id)
            if isinstance(got, Refusal):
                log.warning("live %s refused (%s): %s", kind, got.kind, got.reason)
                self.ack(Ack(self.vehicle_id, seq_of(raw), False, kind, got))
            out.append(got)
        return out

    def _count_refused(self, kind: str, refusal_kind: str) -> None:
        per = self.refused.setdefault(kind, {})
        per[refusal_kind] = per.get(refusal_kind, 0) + 1

    def ack(self, ack: Ack) -> None:
        """Count the answer and publish it on live/ack (JSON: vehicle_id, seq, accepted, kind, refusal)."""
        if ack.accepted:
            self.accepted[ack.kind] = self.accepted.get(ack.kind, 0) + 1
        else:
            self._count_refused(ack.kind, ack.refusal.kind if ack.refusal else "unknown")
        self._put(self._pub_ack, ack_to_json(ack))

    def publish_state(self, state: LiveState, **detail) -> None:
        """The live state on live/state: state, the details given (e.g. seq, target_ned_m,
        distance_m) and the accepted / refused counts."""
        body = {
            **state_body(self.vehicle_id, state, self._clock(), **detail),
            "accepted": dict(self.accepted),
            "refused": {k: dict(v) for k, v in self.refused.items() if v},
        }
        self.last_state = body
        self.state_published += 1
        self._put(self._pub_state, json.dumps(body).encode())

    def _put(self, publisher, payload: bytes) -> None:
        if publisher is None:
            return
        try:
            publisher.put(payload)
        except Exception as exc:  # a closed session must not stop the flight
            log.warning("live inbox: publish failed: %s", exc)

    def summary(self) -> dict:
        """Counters for the flight's report."""
        with self._lock:
            queued, overflow = len(self._queue), self.overflow
        return {
            "received": self.received,
            "pushed": self.pushed,
            "queued": queued,
            "overflow": overflow,
            "accepted": dict(self.accepted),
            "refused": {k: dict(v) for k, v in self.refused.items() if v},
            "refused_total": sum(sum(v.values()) for v in self.refused.values()),
            "states_published": self.state_published,
        }
