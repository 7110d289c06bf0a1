"""The telemetry wire format: key expressions, JSON payloads and their JSON Schemas.

Pure functions (no zenoh import), so the sink, the watcher, the recorder and the tests
share one definition. Keys, one message per control step each:

    <prefix>/<vehicle_id>/state               eta [m, m, m, rad] ENU, nu [m/s, m/s, m/s, rad/s] FLU
    <prefix>/<vehicle_id>/reference           eta_ref (eta_d(t)), ENU
    <prefix>/<vehicle_id>/command             mu sent, mu_nmpc (mu_c), mu_adaptive (mu_hat_u), body FLU
    <prefix>/<vehicle_id>/estimate/observer   d_hat of the momentum observer (command units)
    <prefix>/<vehicle_id>/estimate/adaptive   d_hat and xi_hat of the adaptive law
    <prefix>/<vehicle_id>/timing              solve/compute/loop ms, telemetry age, iterations
    <prefix>/<vehicle_id>/status              controller, solver status, link, publisher counters
    <prefix>/<vehicle_id>/alive               liveliness token (no payload)
    <prefix>/<vehicle_id>/config              queryable: running configuration and status

and from the simulated vehicle (sitl_plant/telemetry.py writes the same schema):

    sitl/<vehicle_id>/state                   true eta, nu; flight mode, armed
    sitl/<vehicle_id>/disturbance             applied d (eq. 40, command units)
    sitl/<vehicle_id>/alive                   liveliness token

Every payload is one JSON object (zenoh encoding application/json, schema suffix
`offboard.telemetry.<topic>/<version>`) with the header vehicle_id, seq, t_s (scenario
time) and stamp_s (sender's wall clock, Unix seconds). Non-finite numbers travel as null.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

from offboard.telemetry.sink import StepSample

SCHEMA_VERSION = 1
DEFAULT_PREFIX = "offboard"
TRUTH_PREFIX = "sitl"
CONTROLLER_TOPICS = ("state", "reference", "command", "estimate/observer", "estimate/adaptive", "timing", "status")
TRUTH_TOPICS = ("state", "disturbance")
ALIVE = "alive"
CONFIG = "config"

_CHUNK = re.compile(r"^[A-Za-z0-9_\-.]+$")


class SchemaError(ValueError):
    """A payload or key that does not follow this schema."""


def default_vehicle_id(instance: int) -> str:
    """The vehicle id a PX4-style instance number gets when none is given (sitl_plant agrees)."""
    return f"v{int(instance)}"


def check_vehicle_id(vehicle_id: str) -> str:
    """A vehicle id is one key-expression chunk: letters, digits, '_', '-', '.'."""
    if not isinstance(vehicle_id, str) or not _CHUNK.match(vehicle_id):
        raise SchemaError(
            f"vehicle id {vehicle_id!r}: use letters, digits, '_', '-' or '.' (no '/', '*', '$', '?', '#', spaces)"
        )
    return vehicle_id


def check_prefix(prefix: str) -> str:
    chunks = prefix.split("/")
    if not prefix or not all(_CHUNK.match(c) for c in chunks):
        raise SchemaError(f"telemetry prefix {prefix!r}: '/'-separated chunks of letters, digits, '_', '-', '.'")
    return prefix


def key(prefix: str, vehicle_id: str, topic: str) -> str:
    return f"{prefix}/{vehicle_id}/{topic}"


@dataclass(frozen=True)
class ParsedKey:
    prefix: str
    vehicle_id: str
    topic: str


def parse_key(key_expr: str, prefixes: tuple[str, ...] = (DEFAULT_PREFIX, TRUTH_PREFIX)) -> ParsedKey | None:
    """'offboard/v3/estimate/observer' -> ParsedKey('offboard', 'v3', 'estimate/observer'); None if foreign."""
    for prefix in sorted(prefixes, key=len, reverse=True):
        if key_expr.startswith(prefix + "/"):
            rest = key_expr[len(prefix) + 1 :].split("/", 1)
            if len(rest) == 2 and rest[0] and rest[1]:
                return ParsedKey(prefix, rest[0], rest[1])
    return None


def encoding_schema(topic: str) -> str:
    """The schema suffix carried in the zenoh encoding, e.g. offboard.telemetry.state/1."""
    return f"offboard.telemetry.{topic.replace('/', '.')}/{SCHEMA_VERSION}"


def _vec(values) -> list:
    return [float(v) if math.isfinite(float(v)) else None for v in values]


def _num(value: float):
    value = float(value)
    return value if math.isfinite(value) else None


def _unvec(values) -> tuple[float, ...]:
    return tuple(math.nan if v is None else float(v) for v in values)


def _unnum(value) -> float:
    return math.nan if value is None else float(value)


def encode_step(sample: StepSample, stamp_s: float, counters: dict | None = None) -> dict[str, dict]:
    """One StepSample -> {topic: JSON-ready dict}; `counters` (the sink's) go into status."""
    head = {"vehicle_id": sample.vehicle_id, "seq": int(sample.seq), "t_s": _num(sample.t_s), "stamp_s": float(stamp_s)}
    return {
        "state": {**head, "eta": _vec(sample.eta), "nu": _vec(sample.nu)},
        "reference": {**head, "eta_ref": _vec(sample.eta_ref)},
        "command": {
            **head,
            "mu": _vec(sample.mu),
            "mu_nmpc": _vec(sample.mu_nmpc),
            "mu_adaptive": _vec(sample.mu_adaptive),
        },
        "estimate/observer": {**head, "d_hat": _vec(sample.d_hat_observer)},
        "estimate/adaptive": {**head, "d_hat": _vec(sample.d_hat_adaptive), "xi_hat": _vec(sample.xi_hat)},
        "timing": {
            **head,
            "solve_ms": _num(sample.solve_ms),
            "compute_ms": _num(sample.compute_ms),
            "loop_ms": _num(sample.loop_ms),
            "telemetry_age_ms": _num(sample.telemetry_age_ms),
            "iterations": int(sample.iterations),
        },
        "status": {
            **head,
            "controller": sample.controller,
            "status": sample.status,
            "ok": bool(sample.ok),
            "fallback": sample.fallback,
            "link": sample.link,
            "extra": _jsonable(sample.extra),
            "publisher": dict(counters or {}),
        },
    }


def _jsonable(extra: dict) -> dict:
    try:
        json.dumps(extra, allow_nan=False)
        return dict(extra)
    except (TypeError, ValueError):
        return {str(k): repr(v) for k, v in extra.items()}


def dumps(payload: dict) -> bytes:
    return json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()


def loads(data: bytes | str) -> dict:
    try:
        obj = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SchemaError(f"payload is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"payload is a JSON {type(obj).__name__}, expected an object")
    return obj


def decode_step(topics: dict[str, dict]) -> StepSample:
    """The inverse of encode_step (publisher counters are not part of a StepSample)."""
    missing = [t for t in CONTROLLER_TOPICS if t not in topics]
    if missing:
        raise SchemaError(f"step is missing topics {missing}")
    try:
        st, ref, cmd = topics["state"], topics["reference"], topics["command"]
        obs, ad, tm, stat = (
            topics["estimate/observer"],
            topics["estimate/adaptive"],
            topics["timing"],
            topics["status"],
        )
        return StepSample(
            vehicle_id=st["vehicle_id"],
            seq=int(st["seq"]),
            t_s=_unnum(st["t_s"]),
            eta=_unvec(st["eta"]),
            nu=_unvec(st["nu"]),
            eta_ref=_unvec(ref["eta_ref"]),
            mu=_unvec(cmd["mu"]),
            d_hat_observer=_unvec(obs["d_hat"]),
            d_hat_adaptive=_unvec(ad["d_hat"]),
            xi_hat=_unvec(ad["xi_hat"]),
            solve_ms=_unnum(tm["solve_ms"]),
            compute_ms=_unnum(tm["compute_ms"]),
            loop_ms=_unnum(tm["loop_ms"]),
            telemetry_age_ms=_unnum(tm["telemetry_age_ms"]),
            controller=stat["controller"],
            status=stat["status"],
            extra=dict(stat["extra"]),
            mu_nmpc=_unvec(cmd["mu_nmpc"]),
            mu_adaptive=_unvec(cmd["mu_adaptive"]),
            iterations=int(tm["iterations"]),
            ok=bool(stat["ok"]),
            fallback=stat["fallback"],
            link=stat["link"],
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"bad step payload: {exc!r}") from None


# --- JSON Schemas (for MCAP channels, Foxglove, and validation in tests) --------------------


def _array(n: int | None, description: str) -> dict:
    s = {"type": "array", "items": {"type": ["number", "null"]}, "description": description}
    if n is not None:
        s["minItems"] = s["maxItems"] = n
    return s


_HEAD = {
    "vehicle_id": {"type": "string"},
    "seq": {"type": "integer", "description": "control step (controller) or publish count (plant)"},
    "t_s": {"type": ["number", "null"], "description": "scenario time [s]"},
    "stamp_s": {"type": "number", "description": "sender wall clock, Unix time [s]"},
}
_ETA = "[x_m, y_m, z_m, psi_rad], inertial ENU (x east, y north, z up, psi CCW from east)"
_NU = "[u_l_m_s forward, u_m_m_s left, u_n_m_s up, omega_rad_s CCW], body FLU"
_MU = "[m/s, m/s, m/s, rad/s], body FLU, command units"
_NUM = {"type": ["number", "null"]}

_BODIES: dict[str, dict] = {
    "state": {"eta": _array(4, _ETA), "nu": _array(4, _NU)},
    "reference": {"eta_ref": _array(4, "eta_d(t) " + _ETA)},
    "command": {
        "mu": _array(4, "sent " + _MU),
        "mu_nmpc": _array(None, "NMPC part mu_c " + _MU + " (empty: unknown)"),
        "mu_adaptive": _array(None, "adaptive part mu_hat_u " + _MU + " (empty: unused)"),
    },
    "estimate/observer": {"d_hat": _array(4, "momentum observer disturbance estimate " + _MU)},
    "estimate/adaptive": {
        "d_hat": _array(4, "adaptive law disturbance estimate " + _MU),
        "xi_hat": _array(None, "adaptive parameter estimate xi_hat (empty: unused)"),
    },
    "timing": {
        "solve_ms": _NUM,
        "compute_ms": _NUM,
        "loop_ms": _NUM,
        "telemetry_age_ms": _NUM,
        "iterations": {"type": "integer", "description": "-1: unknown"},
    },
    "status": {
        "controller": {"type": "string"},
        "status": {"type": "string"},
        "ok": {"type": "boolean"},
        "fallback": {"type": "string", "enum": ["none", "shifted", "hold"]},
        "link": {"type": "string"},
        "extra": {"type": "object"},
        "publisher": {
            "type": "object",
            "description": "sink counters: queued, published, dropped_queue_full, publish_failed, queue_depth",
        },
    },
}
_TRUTH_BODIES: dict[str, dict] = {
    "state": {
        "eta": _array(4, "true " + _ETA),
        "nu": _array(4, "true " + _NU),
        "mode": {"type": "string"},
        "armed": {"type": "boolean"},
    },
    "disturbance": {
        "d": _array(4, "applied disturbance d (eq. 40) " + _MU),
        "t_dist_s": {"type": ["number", "null"], "description": "time d(t) is evaluated at; null on the ground"},
    },
}


def _schema(title: str, body: dict) -> dict:
    props = {**_HEAD, **body}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props),
    }


def json_schema(prefix_kind: str, topic: str) -> dict:
    """JSON Schema of a topic; prefix_kind is 'controller' or 'truth'."""
    bodies = _BODIES if prefix_kind == "controller" else _TRUTH_BODIES
    if topic not in bodies:
        raise SchemaError(f"no schema for {prefix_kind} topic {topic!r}")
    return _schema(f"{'offboard' if prefix_kind == 'controller' else 'sitl'}.{topic.replace('/', '.')}", bodies[topic])


def check_payload(prefix_kind: str, topic: str, payload: dict) -> None:
    """Minimal structural check against json_schema (required keys, vector lengths)."""
    schema = json_schema(prefix_kind, topic)
    missing = [k for k in schema["required"] if k not in payload]
    if missing:
        raise SchemaError(f"{topic}: missing {missing}")
    for name, prop in schema["properties"].items():
        if prop.get("type") == "array":
            if not isinstance(payload[name], list):
                raise SchemaError(f"{topic}.{name}: expected a list")
            if "minItems" in prop and len(payload[name]) != prop["minItems"]:
                raise SchemaError(f"{topic}.{name}: expected {prop['minItems']} values, got {len(payload[name])}")
