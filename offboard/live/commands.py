"""What a planner, an operator or a script may ask of a flying vehicle, and the answers.

Every command names the vehicle it is for (`vehicle_id`) and carries a sender-chosen `seq`
that the acknowledgement repeats. Frames: north/east/down in metres, the autopilot's local NED
(as LOCAL_POSITION_NED); yaw in radians, NED (clockwise from north).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Callable
from dataclasses import dataclass

from offboard.frames import vec_ned_to_enu


@dataclass(frozen=True)
class Goal:
    """Fly to a point and hold there; `speed_m_s` caps the approach (None: the vehicle's limit),
    `yaw_ned_rad` None keeps the present heading."""

    vehicle_id: str
    seq: int
    north_m: float
    east_m: float
    down_m: float
    yaw_ned_rad: float | None = None
    speed_m_s: float | None = None


@dataclass(frozen=True)
class TrajectoryPoint:
    t_s: float  # from the trajectory's start
    north_m: float
    east_m: float
    down_m: float
    yaw_ned_rad: float | None = None


@dataclass(frozen=True)
class Trajectory:
    """Timed points, splined as CSV trajectories are; the first point's t_s is 0."""

    vehicle_id: str
    seq: int
    points: tuple[TrajectoryPoint, ...]


@dataclass(frozen=True)
class Hold:
    """Stop where the reference is (decelerating within the limits) and hold."""

    vehicle_id: str
    seq: int


@dataclass(frozen=True)
class Land:
    """End the live flight: hand back with a landing."""

    vehicle_id: str
    seq: int


Command = Goal | Trajectory | Hold | Land


@dataclass(frozen=True)
class Refusal:
    """Why a command was not accepted: `kind` is one of REFUSAL_KINDS, `reason` a sentence."""

    kind: str
    reason: str


REFUSAL_KINDS = (
    "malformed",  # not JSON / bad CDR / wrong type / missing or extra field
    "non_finite",  # NaN or inf anywhere
    "wrong_vehicle",  # for another vehicle id
    "geofence",  # outside the vehicle file's or --fence geofence
    "min_altitude",  # below [safety] min_altitude_m
    "too_fast",  # asks more speed or acceleration than the vehicle's limits
    "not_flying",  # arrived before the vehicle is live (take-off / approach) or after the end
)


@dataclass(frozen=True)
class Ack:
    """The answer to one command."""

    vehicle_id: str
    seq: int
    accepted: bool
    kind: str  # "goal", "trajectory", "hold", "land"
    refusal: Refusal | None = None


class LiveState(enum.Enum):
    HOLDING = "holding"  # no goal, or arrived and told to hold
    MOVING = "moving"  # flying towards a goal or along a trajectory
    ARRIVED = "arrived"  # within the tolerance of the last goal / the trajectory's end
    LANDING = "landing"  # a land request is being carried out


# --- parsing (JSON over Zenoh) ------------------------------------------------------------------

KINDS = ("goal", "trajectory", "hold", "land")
MAX_PAYLOAD_BYTES = 1 << 20  # a trajectory of some thousand points fits; more is refused unread
MAX_POINTS = 20_000

_COMMON = {"vehicle_id": str, "seq": int}
_GOAL_REQUIRED = ("north_m", "east_m", "down_m")
_GOAL_OPTIONAL = ("yaw_ned_rad", "speed_m_s")
_POINT_REQUIRED = ("t_s", "north_m", "east_m", "down_m")
_POINT_OPTIONAL = ("yaw_ned_rad",)


class _Refused(Exception):
    def __init__(self, kind: str, reason: str):
        super().__init__(reason)
        self.refusal = Refusal(kind, reason)


def _reject_constant(name: str):
    raise _Refused("non_finite", f"the payload holds {name}; every number must be finite")


def _number(obj: dict, name: str, where: str, *, optional: bool = False) -> float | None:
    if name not in obj:
        if optional:
            return None
        raise _Refused("malformed", f"{where}: missing field {name!r}")
    v = obj[name]
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Refused("malformed", f"{where}: field {name!r} must be a number, got {type(v).__name__}")
    try:
        f = float(v)
    except OverflowError:  # an integer too large for a float
        f = math.inf
    if not math.isfinite(f):
        raise _Refused("non_finite", f"{where}: field {name!r} is {v!r}; it must be finite")
    return f


def _fields(obj, allowed: tuple[str, ...], where: str) -> dict:
    if not isinstance(obj, dict):
        raise _Refused("malformed", f"{where}: expected a JSON object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - set(allowed))
    if unknown:
        raise _Refused(
            "malformed", f"{where}: unknown field(s) {', '.join(map(repr, unknown))}; known: {', '.join(allowed)}"
        )
    return obj


def _header(obj: dict, kind: str, vehicle_id: str) -> tuple[str, int]:
    for name, typ in _COMMON.items():
        if name not in obj:
            raise _Refused("malformed", f"{kind}: missing field {name!r}")
        v = obj[name]
        if isinstance(v, bool) or not isinstance(v, typ):
            raise _Refused("malformed", f"{kind}: field {name!r} must be {typ.__name__}, got {type(v).__name__}")
    if obj["seq"] < 0 or obj["seq"] >= 1 << 63:
        raise _Refused("malformed", f"{kind}: field 'seq' must be in 0..2**63-1, got {obj['seq']}")
    if obj["vehicle_id"] != vehicle_id:
        raise _Refused("wrong_vehicle", f"{kind} for vehicle {obj['vehicle_id']!r}; this is {vehicle_id!r}")
    return obj["vehicle_id"], obj["seq"]


def _points_from_json(items, kind: str) -> list[TrajectoryPoint]:
    if not isinstance(items, list):
        raise _Refused("malformed", f"{kind}: field 'points' must be a list, got {type(items).__name__}")
    out = []
    for i, p in enumerate(items):
        where = f"{kind}: points[{i}]"
        _fields(p, _POINT_REQUIRED + _POINT_OPTIONAL, where)
        t, n, e, d = (_number(p, k, where) for k in _POINT_REQUIRED)
        out.append(TrajectoryPoint(t, n, e, d, _number(p, "yaw_ned_rad", where, optional=True)))
    return out


def _points_from_csv(body, kind: str) -> list[TrajectoryPoint]:
    """The CSV body `--trajectory` reads (ENU, yaw CCW from east), by its own reader, as NED points."""
    from flightspec.reader import SpecError
    from flightspec.trajectory import parse_csv_trajectory
    from offboard.frames import yaw_enu_to_ned_rad

    if not isinstance(body, str):
        raise _Refused("malformed", f"{kind}: field 'csv' must be a string, got {type(body).__name__}")
    try:
        traj = parse_csv_trajectory(body, f"{kind} csv")
    except SpecError as exc:
        raise _Refused("malformed", str(exc)) from None
    except ValueError as exc:  # the spline's own checks
        raise _Refused("malformed", f"{kind} csv: {exc}") from None
    return [
        TrajectoryPoint(float(t), float(y), float(x), -float(z), float(yaw_enu_to_ned_rad(float(yaw))))
        for t, (x, y, z, yaw) in zip(traj.times_s, traj.points, strict=True)
    ]


def _trajectory(obj: dict, kind: str, vid: str, seq: int) -> Trajectory:
    if ("points" in obj) == ("csv" in obj):
        raise _Refused("malformed", f"{kind}: give exactly one of 'points' or 'csv'")
    pts = _points_from_json(obj["points"], kind) if "points" in obj else _points_from_csv(obj["csv"], kind)
    if len(pts) < 2:
        raise _Refused("malformed", f"{kind}: {len(pts)} point(s); a trajectory needs at least 2")
    if len(pts) > MAX_POINTS:
        raise _Refused("malformed", f"{kind}: {len(pts)} points; at most {MAX_POINTS} are accepted")
    for i in range(1, len(pts)):
        if pts[i].t_s <= pts[i - 1].t_s:
            raise _Refused(
                "malformed",
                f"{kind}: points[{i}].t_s {pts[i].t_s:g} s does not increase (previous {pts[i - 1].t_s:g} s)",
            )
    t0 = pts[0].t_s  # times count from the trajectory's start
    return Trajectory(
        vid, seq, tuple(TrajectoryPoint(p.t_s - t0, p.north_m, p.east_m, p.down_m, p.yaw_ned_rad) for p in pts)
    )


def parse_json(kind: str, payload: bytes, vehicle_id: str) -> Command | Refusal:
    """One command from its key's last chunk (`kind`) and JSON body; strict, never raises."""
    try:
        return _parse(kind, payload, vehicle_id)
    except _Refused as r:
        return r.refusal
    except (RecursionError, MemoryError):
        return Refusal("malformed", f"{kind}: payload nested too deeply or too large")


def _parse(kind: str, payload: bytes, vehicle_id: str) -> Command:
    if kind not in KINDS:
        raise _Refused("malformed", f"unknown command {kind!r}; known: {', '.join(KINDS)}")
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise _Refused("malformed", f"{kind}: payload must be bytes")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise _Refused("malformed", f"{kind}: payload of {len(payload)} bytes; at most {MAX_PAYLOAD_BYTES}")
    try:
        text = bytes(payload).decode("utf-8")
        obj = json.loads(text, parse_constant=_reject_constant)
    except UnicodeDecodeError as exc:
        raise _Refused("malformed", f"{kind}: payload is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise _Refused("malformed", f"{kind}: not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    if kind == "goal":
        allowed = (*_COMMON, *_GOAL_REQUIRED, *_GOAL_OPTIONAL)
    elif kind == "trajectory":
        allowed = (*_COMMON, "points", "csv")
    else:
        allowed = tuple(_COMMON)
    _fields(obj, allowed, kind)
    vid, seq = _header(obj, kind, vehicle_id)
    if kind == "hold":
        return Hold(vid, seq)
    if kind == "land":
        return Land(vid, seq)
    if kind == "trajectory":
        return _trajectory(obj, kind, vid, seq)
    n, e, d = (_number(obj, k, kind) for k in _GOAL_REQUIRED)
    speed = _number(obj, "speed_m_s", kind, optional=True)
    if speed is not None and speed <= 0:
        raise _Refused("malformed", f"{kind}: field 'speed_m_s' must be positive, got {speed:g}")
    return Goal(vid, seq, n, e, d, _number(obj, "yaw_ned_rad", kind, optional=True), speed)


def seq_of(payload: bytes) -> int:
    """The sender's seq for acknowledging a refused payload: -1 when it cannot be read."""
    try:
        obj = json.loads(bytes(payload).decode("utf-8"), parse_constant=lambda _c: None)
    except (ValueError, RecursionError, MemoryError, TypeError):
        return -1
    seq = obj.get("seq") if isinstance(obj, dict) else None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) and 0 <= seq < 1 << 63 else -1


def kind_of(cmd: Command) -> str:
    return {Goal: "goal", Trajectory: "trajectory", Hold: "hold", Land: "land"}[type(cmd)]


def to_json(cmd: Command) -> bytes:
    """The wire form parse_json reads back (the CLI and tests send these)."""
    body = dataclasses.asdict(cmd)
    if isinstance(cmd, Trajectory):
        body["points"] = [{k: v for k, v in p.items() if v is not None} for p in body["points"]]
    return json.dumps({k: v for k, v in body.items() if v is not None}).encode()


def ack_to_json(ack: Ack) -> bytes:
    body = {"vehicle_id": ack.vehicle_id, "seq": ack.seq, "accepted": ack.accepted, "kind": ack.kind}
    if ack.refusal is not None:
        body["refusal"] = {"kind": ack.refusal.kind, "reason": ack.refusal.reason}
    return json.dumps(body).encode()


def ack_from_json(payload: bytes) -> Ack:
    """Raises ValueError / KeyError / TypeError on a payload that is not an ack."""
    d = json.loads(bytes(payload).decode("utf-8"))
    r = d.get("refusal")
    return Ack(
        str(d["vehicle_id"]),
        int(d["seq"]),
        bool(d["accepted"]),
        str(d["kind"]),
        Refusal(str(r["kind"]), str(r["reason"])) if r else None,
    )


# --- validation (the vehicle's limits) ----------------------------------------------------------


def _positions(cmd: Command) -> list[tuple[str, float, float, float]]:
    if isinstance(cmd, Goal):
        return [("goal", cmd.north_m, cmd.east_m, cmd.down_m)]
    if isinstance(cmd, Trajectory):
        return [(f"point {i} (t {p.t_s:g} s)", p.north_m, p.east_m, p.down_m) for i, p in enumerate(cmd.points)]
    return []


def validate(
    cmd: Command,
    safety,
    fence=None,
    limits_check: Callable[[Command], str | None] | None = None,
    *,
    max_speed_m_s: float | None = None,
) -> Refusal | None:
    """None when `cmd` may be flown: inside the fence (`fence`, else the vehicle file's), not below
    [safety] min_altitude_m, no faster than `max_speed_m_s` (a trajectory: point to point) and
    whatever `limits_check` (e.g. the reference model's own check) says. Hold and land always pass."""
    fence = fence if fence is not None else getattr(safety, "geofence", None)
    for where, n, e, d in _positions(cmd):
        height_m = -d
        if height_m < safety.min_altitude_m:
            return Refusal(
                "min_altitude",
                f"{where} at height {height_m:g} m (down {d:g} m) is below the minimum altitude "
                f"{safety.min_altitude_m:g} m ([safety] min_altitude_m)",
            )
        if fence is not None:
            enu = vec_ned_to_enu((n, e, d))
            if not fence.contains(enu):
                return Refusal(
                    "geofence",
                    f"{where} at north {n:g} east {e:g} down {d:g} m is outside the geofence ({fence.describe()})",
                )
    if max_speed_m_s is not None:
        if isinstance(cmd, Goal) and cmd.speed_m_s is not None and cmd.speed_m_s > max_speed_m_s:
            return Refusal("too_fast", f"goal speed {cmd.speed_m_s:g} m/s is above the vehicle's {max_speed_m_s:g} m/s")
        if isinstance(cmd, Trajectory):
            for i in range(1, len(cmd.points)):
                a, b = cmd.points[i - 1], cmd.points[i]
                dist_m = math.dist((a.north_m, a.east_m, a.down_m), (b.north_m, b.east_m, b.down_m))
                speed = dist_m / (b.t_s - a.t_s)
                if speed > max_speed_m_s:
                    return Refusal(
                        "too_fast",
                        f"trajectory points {i - 1}->{i} need {speed:.3g} m/s; "
                        f"the vehicle's limit is {max_speed_m_s:g} m/s",
                    )
    if limits_check is not None and not isinstance(cmd, (Hold, Land)):
        reason = limits_check(cmd)
        if reason:
            return Refusal("too_fast", reason)
    return None


def jsonable(value):
    """numpy arrays and tuples to lists, non-finite floats to null (JSON has no NaN), enums to values."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, LiveState):
        return value.value
    return value


def state_body(vehicle_id: str, state: LiveState, stamp_s: float, **detail) -> dict:
    """The live state as both ways out carry it (Zenoh live/state, ROS 2 live_state): vehicle_id,
    state, stamp_s, then the details."""
    return {"vehicle_id": vehicle_id, "state": state.value, "stamp_s": float(stamp_s), **jsonable(detail)}
