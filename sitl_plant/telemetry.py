"""Ground truth over Zenoh: what the simulated vehicle really does, for tools to compare with.

    sitl/<vehicle_id>/state        {vehicle_id, seq, t_s, stamp_s, eta, nu, mode, armed}
    sitl/<vehicle_id>/disturbance  {vehicle_id, seq, t_s, stamp_s, d, t_dist_s}
    sitl/<vehicle_id>/alive        liveliness token

eta [x_m, y_m, z_m, psi_rad] ENU, nu [u_l, u_m, u_n m/s, omega rad/s] body FLU, d the
applied disturbance of eq. (40) in command units; t_s is simulation time, stamp_s the wall
clock (Unix s), non-finite numbers are null. JSON, zenoh encoding application/json.
This is the same schema as offboard/telemetry/schema.py (the packages never import each
other; tests/unit/telemetry/test_truth_schema.py checks they agree).

The loop calls publish(); a daemon thread does the zenoh work from a bounded queue that
drops the oldest sample when full, so the physics never waits on the network.
Session defaults match `offboard`: peer, loopback, multicast scouting off; with no endpoint
the first process listens on tcp/127.0.0.1:7447 ($OFFBOARD_ZENOH_RENDEZVOUS_PORT) and later
ones connect to it.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import sys
import time
from pathlib import Path

from flightspec.drain import DrainQueue

PREFIX = "sitl"
SCHEMA_VERSION = 1
_CHUNK = re.compile(r"^[A-Za-z0-9_\-.]+$")


def default_vehicle_id(instance: int) -> str:
    """Must match offboard.telemetry.schema.default_vehicle_id."""
    return f"v{int(instance)}"


def valid_vehicle_id(text: str) -> bool:
    return bool(_CHUNK.match(text))


def _vec(values) -> list:
    return [float(v) if math.isfinite(float(v)) else None for v in values]


def truth_payloads(
    vehicle_id: str, seq: int, t_s: float, stamp_s: float, eta, nu, d, t_dist_s, mode: str, armed: bool
) -> dict[str, dict]:
    head = {"vehicle_id": vehicle_id, "seq": int(seq), "t_s": float(t_s), "stamp_s": float(stamp_s)}
    return {
        "state": {**head, "eta": _vec(eta), "nu": _vec(nu), "mode": str(mode), "armed": bool(armed)},
        "disturbance": {**head, "d": _vec(d), "t_dist_s": None if t_dist_s is None else float(t_dist_s)},
    }


def add_args(ap) -> None:
    g = ap.add_argument_group("zenoh truth telemetry (off unless --zenoh or an endpoint is given)")
    g.add_argument("--zenoh", action="store_true", help="publish ground truth under sitl/<vehicle-id>/")
    g.add_argument("--vehicle-id", default=None, help="key chunk for this vehicle (default v<instance>)")
    g.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="EP",
        help="endpoint to dial (repeatable; default: join or start the loopback hub tcp/127.0.0.1:7447)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="EP",
        help="endpoint to listen on (repeatable; default: the loopback hub, if no one holds it)",
    )
    g.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config file (default: none)")


def wanted(args) -> bool:
    return bool(args.zenoh or args.zenoh_connect or args.zenoh_listen or args.zenoh_config)


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _open_session(connect, listen, config_file):
    import zenoh

    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    if not config_file:
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5(
            "connect/retry", '{"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}'
        )
    connect, listen = list(connect or ()), list(listen or ())
    if not connect and not listen and not config_file:
        port = int(os.environ.get("OFFBOARD_ZENOH_RENDEZVOUS_PORT") or 7447)
        rv = f"tcp/127.0.0.1:{port}"
        listen, connect = ([rv], []) if _port_free(port) else (["tcp/127.0.0.1:0"], [rv])
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    elif not config_file:
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(conf)


class TruthPublisher:
    """Publishes the plant's true state; constructing does no I/O (open()/close())."""

    def __init__(self, vehicle_id: str, connect=(), listen=(), config_file=None, queue_size: int = 32):
        if not valid_vehicle_id(vehicle_id):
            raise ValueError(f"vehicle id {vehicle_id!r}: use letters, digits, '_', '-' or '.'")
        self.vehicle_id = vehicle_id
        self._endpoints = (tuple(connect or ()), tuple(listen or ()), config_file)
        self._queue = DrainQueue(self._send, queue_size, "sitl-truth")
        self._session = None
        self._pubs: dict = {}
        self._token = None
        self.seq = 0
        self.published = 0
        self.failed = 0
        self.error: str | None = None

    @property
    def dropped(self) -> int:
        return self._queue.dropped

    def open(self) -> TruthPublisher:
        try:
            self._session = self._connect()
            self._declare()
        except Exception as exc:  # truth telemetry is optional: the plant flies on
            self.error = str(exc)
            print(f"sitl-plant: zenoh truth telemetry off: {exc}", file=sys.stderr, flush=True)
        self._queue.start()
        return self

    # the transport: a subclass (sitl_plant/ros2.py) replaces these three
    def _connect(self):
        return _open_session(*self._endpoints)

    def _declare(self) -> None:
        import zenoh

        for topic in ("state", "disturbance"):
            enc = zenoh.Encoding.APPLICATION_JSON.with_schema(f"sitl.truth.{topic}/{SCHEMA_VERSION}")
            self._pubs[topic] = self._session.declare_publisher(
                f"{PREFIX}/{self.vehicle_id}/{topic}", encoding=enc, congestion_control=zenoh.CongestionControl.DROP
            )
        self._token = self._session.liveliness().declare_token(f"{PREFIX}/{self.vehicle_id}/alive")

    def _emit(self, item) -> None:
        seq, t_s, stamp, eta, nu, d, t_dist, mode, armed = item
        for topic, payload in truth_payloads(self.vehicle_id, seq, t_s, stamp, eta, nu, d, t_dist, mode, armed).items():
            self._pubs[topic].put(json.dumps(payload, allow_nan=False, separators=(",", ":")))

    def _release(self) -> None:
        if self._session is not None:
            try:
                self._session.close()
            except Exception:
                pass
            self._session = None

    def publish(self, t_s: float, eta, nu, d, t_dist_s, mode: str, armed: bool) -> None:
        item = (self.seq, t_s, time.time(), tuple(eta), tuple(nu), tuple(d), t_dist_s, mode, armed)
        self.seq += 1
        self._queue.put(item)

    def _send(self, item) -> None:
        if not self._pubs:
            self.failed += 1
            return
        try:
            self._emit(item)
            self.published += 1
        except Exception:
            self.failed += 1

    def close(self) -> None:
        self._queue.close()
        self._release()

    def summary(self) -> dict:
        return {
            "vehicle_id": self.vehicle_id,
            "published": self.published,
            "dropped": self.dropped,
            "failed": self.failed,
            "error": self.error,
        }
