"""MCAP recordings of telemetry (what `offboard record` writes, Foxglove opens, `offboard plot` reads).

One MCAP channel per zenoh key (topic = the key, e.g. `offboard/v1/state`), message
encoding `json`, schema encoding `jsonschema` (the schemas in offboard.telemetry.schema).
log_time is the recorder's receive time, publish_time the sender's stamp_s. Liveliness
changes are recorded on the `.../alive` key as {"alive": bool}.

Beside them, the same data as ROS 2 well-known messages (schema encoding `ros2msg`,
message encoding `cdr`), so Foxglove's 3D panel shows the vehicle and paths with no setup:
`/<id>/odom`, `/tf`, `/<id>/reference/pose`, `/<id>/cmd_vel`, `/<id>/estimate/*`,
`/<id>/solver/timing`, `/<id>/truth/*` (offboard.telemetry.ros2_sink's mapping), and, once a
second, `/<id>/path` (flown) and `/<id>/reference/path` (eta_d seen so far) as nav_msgs/Path.
Needs the ros2 extra (rosbags); without it only the JSON channels are written.
"""

from __future__ import annotations

import json
import math
import struct
from collections import defaultdict
from pathlib import Path

import numpy as np

from offboard.experiment.trace import Trace, read_rows_checked
from offboard.telemetry import schema
from offboard.telemetry.listener import Event

ALIVE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "liveliness",
    "type": "object",
    "properties": {"alive": {"type": "boolean"}, "rx_s": {"type": "number"}},
    "required": ["alive"],
}


PATH_MAX_POSES = 500


def _ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


def _ros2_available() -> bool:
    try:
        from flightspec.ros2.messages import typestore

        typestore()
        return True
    except RuntimeError:
        return False


def _decimate(rows: list, n: int) -> list:
    if len(rows) <= n:
        return list(rows)
    idx = np.linspace(0, len(rows) - 1, n).round().astype(int)
    return [rows[i] for i in idx]


class McapRecorder:
    """Writes Events to an MCAP file; call close() (or use `with`) to finish it with its index.

    The file is unbuffered: every finished chunk reaches the OS at once, so a recorder that is
    killed loses only the chunk it was filling (64 KiB: about 2 s of one vehicle at 30 Hz), and
    `read_messages` reads the rest back without the missing footer."""

    def __init__(
        self, path: str | Path, prefix: str = schema.DEFAULT_PREFIX, chunk_size: int = 64 * 1024, ros2: bool = True
    ):
        self.path = Path(path)
        self.ros2 = ros2 and _ros2_available()
        self._paths: dict[tuple[str, str], list] = defaultdict(list)  # (vehicle, "path"|"reference/path") -> etas
        self._path_sent_s: dict[str, float] = {}
        self.ros2_messages = 0
        self.prefix = prefix
        self._chunk_size = chunk_size
        self._fh = None
        self._writer = None
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = defaultdict(int)
        self.messages = 0

    def open(self) -> McapRecorder:
        from mcap.writer import Writer

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb", buffering=0)
        self._writer = Writer(self._fh, chunk_size=self._chunk_size)
        self._writer.start(profile="", library="offboard record")
        return self

    def _schema_id(self, kind: str, topic: str) -> int:
        k = (kind, topic)
        if k not in self._schemas:
            if kind == "alive":
                body, name = ALIVE_SCHEMA, "offboard.alive"
            else:
                try:
                    body = schema.json_schema(kind, topic)
                    name = body["title"]
                except schema.SchemaError:
                    return 0
            self._schemas[k] = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(body).encode()
            )
        return self._schemas[k]

    def write(self, ev: Event) -> None:
        if ev.kind == "alive":
            sid, data = self._schema_id("alive", schema.ALIVE), schema.dumps({"alive": ev.alive, "rx_s": ev.rx_s})
            publish_s = ev.rx_s
        else:
            kind = "controller" if ev.prefix == self.prefix else "truth"
            sid = self._schema_id(kind, ev.topic)
            data = ev.raw or schema.dumps(ev.payload)
            publish_s = ev.payload.get("stamp_s") or ev.rx_s
        ch = self._channels.get(ev.key)
        if ch is None:
            ch = self._channels[ev.key] = self._writer.register_channel(
                topic=ev.key,
                message_encoding="json",
                schema_id=sid,
                metadata={"vehicle_id": ev.vehicle_id, "source": ev.prefix},
            )
        self._seq[ch] += 1
        self._writer.add_message(
            channel_id=ch, log_time=_ns(ev.rx_s), data=data, publish_time=_ns(float(publish_s)), sequence=self._seq[ch]
        )
        self.messages += 1
        if self.ros2 and ev.kind != "alive":
            self._write_ros2(ev, "controller" if ev.prefix == self.prefix else "truth", float(publish_s))

    # -- the ROS 2 well-known channels ---------------------------------------------------------
    def _write_ros2(self, ev: Event, kind: str, publish_s: float) -> None:
        from flightspec.ros2 import messages as msgs
        from offboard.telemetry.ros2_sink import step_messages, truth_messages

        stamp_ns = _ns(publish_s)
        mapping = step_messages if kind == "controller" else truth_messages
        try:
            out = mapping(ev.topic, ev.payload, stamp_ns)
        except (KeyError, TypeError, ValueError):
            return  # a payload this mapping cannot read: JSON only
        for topic, msgtype, msg in out:
            self._add_ros2(ev, topic, msgtype, msgs.serialize(msg, msgtype), stamp_ns)
        if kind != "controller" or ev.topic not in ("state", "reference"):
            return
        field = "eta" if ev.topic == "state" else "eta_ref"
        eta = ev.payload.get(field) or []
        if len(eta) == 4 and all(isinstance(v, (int, float)) for v in eta):
            rows = self._paths[(ev.vehicle_id, "path" if ev.topic == "state" else "reference/path")]
            rows.append(eta)
            if len(rows) > 4 * PATH_MAX_POSES:  # bounded memory on long flights: keep every other
                del rows[1:-1:2]
        last = self._path_sent_s.get(ev.vehicle_id)
        if ev.topic == "state" and (last is None or publish_s - last >= 1.0):
            self._path_sent_s[ev.vehicle_id] = publish_s
            for name in ("path", "reference/path"):
                etas = _decimate(self._paths[(ev.vehicle_id, name)], PATH_MAX_POSES)
                if etas:
                    self._add_ros2(ev, name, msgs.PATH, msgs.serialize(msgs.path(stamp_ns, etas), msgs.PATH), stamp_ns)

    def _add_ros2(self, ev: Event, topic: str, msgtype: str, cdr: bytes, stamp_ns: int) -> None:
        from flightspec.ros2 import messages as msgs

        fq = topic if topic.startswith("/") else f"/{ev.vehicle_id}/{topic}"
        key = ("ros2", msgtype)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(
                name=msgtype, encoding="ros2msg", data=msgs.msgdef(msgtype).encode()
            )
        ch = self._channels.get(fq)
        if ch is None:
            ch = self._channels[fq] = self._writer.register_channel(
                topic=fq,
                message_encoding="cdr",
                schema_id=self._schemas[key],
                metadata={"vehicle_id": ev.vehicle_id, "source": ev.prefix},
            )
        self._seq[ch] += 1
        self._writer.add_message(
            channel_id=ch, log_time=_ns(ev.rx_s), data=cdr, publish_time=stamp_ns, sequence=self._seq[ch]
        )
        self.ros2_messages += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._writer = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> McapRecorder:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def read_messages(path: str | Path, recovery: dict | None = None):
    """Yield (topic, payload dict, log_time_s) from an MCAP recording, in log-time order.

    A recording a crash cut short (no summary or footer: the recorder was killed) is read
    record by record up to where it breaks; `recovery`, if given, then receives
    {"messages": n, "stopped": why}. A file that is not MCAP at all still raises."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader, make_reader

    with Path(path).open("rb") as fh:
        try:
            reader = make_reader(fh)
            complete = reader.get_summary() is not None
        except (McapError, EOFError, ValueError, struct.error):
            complete = False
        if complete:
            messages = (
                (channel.topic, message.data, message.log_time) for _schema, channel, message in reader.iter_messages()
            )
        else:
            fh.seek(0)
            got, stopped = [], None
            try:
                for _schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                    got.append((channel.topic, message.data, message.log_time))
            except (McapError, EOFError, ValueError, struct.error) as exc:
                if not got and fh.tell() < 64:  # not even the header and a first record: not an MCAP
                    raise
                stopped = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            got.sort(key=lambda m: m[2])
            if recovery is not None:
                recovery.update(messages=len(got), stopped=stopped or "end of data without a footer")
            messages = iter(got)
        for topic, data, log_time in messages:
            try:
                payload = schema.loads(data)
            except schema.SchemaError:
                continue
            yield topic, payload, log_time / 1e9


class _Step:
    """The attributes Trace.append reads from a ControlStep, rebuilt from telemetry."""

    def __init__(self, topics: dict):
        cmd, stat, tm = topics["command"], topics["status"], topics["timing"]
        vec = lambda v: np.array([math.nan if x is None else x for x in v], float)  # noqa: E731
        self.eta_ref = vec(topics["reference"]["eta_ref"])
        self.mu = vec(cmd["mu"])
        self.mu_nmpc = vec(cmd["mu_nmpc"]) if cmd["mu_nmpc"] else self.mu.copy()
        self.mu_adaptive = vec(cmd["mu_adaptive"]) if cmd["mu_adaptive"] else np.zeros(4)
        self.d_hat_observer = vec(topics["estimate/observer"]["d_hat"])
        self.d_hat_adaptive = vec(topics["estimate/adaptive"]["d_hat"])
        self.solve_ms = math.nan if tm["solve_ms"] is None else tm["solve_ms"]
        self.iterations = tm["iterations"]
        self.ok = stat["ok"]
        self.fallback = stat["fallback"]
        self.compute_ms = tm["compute_ms"]


def _phase(step: dict) -> str:
    return str(step["status"].get("status", "")).split(":", 1)[0]


def traces_from_recording(
    path: str | Path,
    prefix: str = schema.DEFAULT_PREFIX,
    truth_prefix: str = schema.TRUTH_PREFIX,
    phases: tuple[str, ...] | None = ("track",),
    recovery: dict | None = None,
) -> dict[str, Trace]:
    """One Trace per (vehicle, controller) in the recording, named '<vehicle> <controller>'.

    Only steps whose status is one of `phases` are kept (`offboard run` reports its loop
    phase there: the scenario is flown in "track"); a vehicle with no such step keeps all,
    and phases=None keeps all. d_true is the plant's applied disturbance last published
    before each step (wall stamps). `recovery`: see read_messages (a file a crash cut short)."""
    steps: dict[tuple[str, int], dict] = defaultdict(dict)
    truth: dict[str, list[tuple[float, list]]] = defaultdict(list)
    for topic, payload, _log_s in read_messages(path, recovery):
        parsed = schema.parse_key(topic, (prefix, truth_prefix))
        if parsed is None:
            continue
        if parsed.prefix == truth_prefix:
            if parsed.topic == "disturbance":
                truth[parsed.vehicle_id].append((payload.get("stamp_s", 0.0), payload.get("d")))
        elif parsed.topic in schema.CONTROLLER_TOPICS and "seq" in payload:
            steps[(parsed.vehicle_id, int(payload["seq"]))][parsed.topic] = payload
    traces: dict[str, Trace] = {}
    for vid in sorted({v for v, _ in steps}):
        seqs = sorted(s for v, s in steps if v == vid)
        complete = [steps[(vid, s)] for s in seqs if len(steps[(vid, s)]) == len(schema.CONTROLLER_TOPICS)]
        if phases is not None and any(_phase(c) in phases for c in complete):
            complete = [c for c in complete if _phase(c) in phases]
        if not complete:
            continue
        truth_s = sorted(truth.get(vid, []), key=lambda x: x[0])
        stamps = np.array([s for s, _ in truth_s])
        ts = np.array([c["state"]["t_s"] for c in complete], float)
        dt = float(np.median(np.diff(ts))) if len(ts) > 1 else 1 / 30
        for c in complete:
            name = f"{vid} {c['status']['controller']}"
            tr = traces.setdefault(name, Trace(name, dt))
            d_true = None
            if len(stamps):
                i = int(np.searchsorted(stamps, c["state"]["stamp_s"], side="right")) - 1
                if i >= 0 and truth_s[i][1] is not None:
                    d_true = [math.nan if x is None else x for x in truth_s[i][1]]
            eta = [math.nan if x is None else x for x in c["state"]["eta"]]
            nu = [math.nan if x is None else x for x in c["state"]["nu"]]
            step_ms = c["timing"]["loop_ms"] if c["timing"]["loop_ms"] is not None else math.nan
            tr.append(c["state"]["t_s"], eta, nu, _Step(c), d_true, step_ms)
    return traces


def trace_from_csv(path: str | Path, recovery: dict | None = None) -> Trace:
    """Read back a CSV written by Trace.write_csv (a report directory's per-controller file),
    or the `<controller>.csv.part` spool a flight that did not finish left behind: its
    complete rows, without a last row the crash cut short (`recovery` gets the counts)."""
    path = Path(path)
    name = path.name.removesuffix(".part").removesuffix(".csv")
    rows, cut = read_rows_checked(path)
    if recovery is not None and (cut or path.name.endswith(".part")):
        recovery.update(rows=len(rows["t"]), cut_row=cut)
    t = np.asarray(rows["t"], float)
    tr = Trace(name, float(np.median(np.diff(t))) if len(t) > 1 else 1 / 30)
    tr.rows.update(rows)
    return tr
