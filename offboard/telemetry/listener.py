"""The receiving side: subscribe to controller and plant telemetry, reassemble steps.

TelemetryListener turns zenoh samples (on zenoh's threads) into `Event`s on a queue the
caller drains on its own thread. StepAssembler (pure) joins the seven controller topics
of one (vehicle, seq) into one step record and attaches the latest plant truth.
"""

from __future__ import annotations

import math
import queue
import time
from dataclasses import dataclass, field

from offboard.telemetry import schema


@dataclass(frozen=True)
class Event:
    kind: str  # "data" or "alive"
    key: str
    prefix: str
    vehicle_id: str
    topic: str
    payload: dict | None  # data: the JSON object; alive: None
    rx_s: float  # receiver wall clock
    alive: bool = True  # alive events: token appeared (True) or vanished (False)
    raw: bytes = b""
    encoding: str = ""


class TelemetryListener:
    """Subscribes on an open session; `events` is a queue of Event. Bad payloads are counted."""

    def __init__(
        self,
        session,
        prefix: str = schema.DEFAULT_PREFIX,
        truth_prefix: str = schema.TRUTH_PREFIX,
        vehicle: str = "all",
        max_events: int = 100_000,
    ):
        self.prefix = schema.check_prefix(prefix)
        self.truth_prefix = schema.check_prefix(truth_prefix)
        self.vehicle = "*" if vehicle in ("all", "*") else schema.check_vehicle_id(vehicle)
        self.events: queue.Queue[Event] = queue.Queue(maxsize=max_events)
        self.bad_payloads = 0
        self.overflow = 0
        self._session = session
        self._subs: list = []

    def start(self) -> TelemetryListener:
        s = self._session
        for prefix in (self.prefix, self.truth_prefix):
            self._subs.append(s.declare_subscriber(f"{prefix}/{self.vehicle}/**", self._on_sample))
            self._subs.append(
                s.liveliness().declare_subscriber(
                    f"{prefix}/{self.vehicle}/{schema.ALIVE}", self._on_alive, history=True
                )
            )
        return self

    def stop(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []

    def _push(self, ev: Event) -> None:
        try:
            self.events.put_nowait(ev)
        except queue.Full:
            self.overflow += 1

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        parsed = schema.parse_key(key, (self.prefix, self.truth_prefix))
        if parsed is None:
            return
        raw = sample.payload.to_bytes()
        try:
            payload = schema.loads(raw)
        except schema.SchemaError:
            self.bad_payloads += 1
            return
        self._push(
            Event(
                "data",
                key,
                parsed.prefix,
                parsed.vehicle_id,
                parsed.topic,
                payload,
                time.time(),
                raw=raw,
                encoding=str(sample.encoding),
            )
        )

    def _on_alive(self, sample) -> None:
        key = str(sample.key_expr)
        parsed = schema.parse_key(key, (self.prefix, self.truth_prefix))
        if parsed is None:
            return
        appeared = "PUT" in str(sample.kind).upper()
        self._push(
            Event("alive", key, parsed.prefix, parsed.vehicle_id, parsed.topic, None, time.time(), alive=appeared)
        )


@dataclass
class _Partial:
    topics: dict = field(default_factory=dict)
    first_rx_s: float = 0.0


class StepAssembler:
    """Joins controller topics by (vehicle, seq); emits when all seven arrived."""

    def __init__(self, prefix: str = schema.DEFAULT_PREFIX, max_pending: int = 8):
        self.prefix = prefix
        self.max_pending = max_pending
        self.truth: dict[str, dict[str, dict]] = {}
        self.incomplete = 0
        self._pending: dict[tuple[str, int], _Partial] = {}

    def feed(self, ev: Event) -> dict | None:
        if ev.kind != "data":
            return None
        if ev.prefix != self.prefix:
            if ev.topic in schema.TRUTH_TOPICS:
                self.truth.setdefault(ev.vehicle_id, {})[ev.topic] = ev.payload
            return None
        if ev.topic not in schema.CONTROLLER_TOPICS:
            return None
        try:
            seq = int(ev.payload["seq"])
        except (KeyError, TypeError, ValueError):
            return None
        k = (ev.vehicle_id, seq)
        part = self._pending.get(k)
        if part is None:
            part = self._pending[k] = _Partial(first_rx_s=ev.rx_s)
            self._evict(ev.vehicle_id, seq)
        part.topics[ev.topic] = ev.payload
        if len(part.topics) < len(schema.CONTROLLER_TOPICS):
            return None
        del self._pending[k]
        state = part.topics["state"]
        record = {
            "vehicle_id": ev.vehicle_id,
            "seq": seq,
            "t_s": state.get("t_s"),
            "stamp_s": state.get("stamp_s"),
            "rx_s": ev.rx_s,
        }
        record.update(part.topics)
        record["truth"] = self.truth.get(ev.vehicle_id)
        return record

    def _evict(self, vehicle_id: str, seq: int) -> None:
        stale = [k for k in self._pending if k[0] == vehicle_id and k[1] <= seq - self.max_pending]
        for k in stale:
            del self._pending[k]
            self.incomplete += 1


def tracking_errors(record: dict) -> tuple[float, float]:
    """(|p_ref - p| [m], psi_ref - psi wrapped [rad]) of a step record."""
    eta = [math.nan if v is None else v for v in record["state"]["eta"]]
    ref = [math.nan if v is None else v for v in record["reference"]["eta_ref"]]
    pos = math.sqrt(sum((r - e) ** 2 for r, e in zip(ref[:3], eta[:3])))
    dpsi = math.atan2(math.sin(ref[3] - eta[3]), math.cos(ref[3] - eta[3]))
    return pos, dpsi
