"""Hypothesis strategies shared by the fuzz tests: MAVLink messages, TOML documents."""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

INT_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
FLOATS = st.one_of(st.floats(width=32), st.sampled_from([0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e30]))
SPECIAL = {
    "command": [400, 176, 22, 21, 20, 511, 512, 520, 410],
    "target_system": [0, 1],
    "target_component": [0, 1],
    "coordinate_frame": [1, 7, 8, 9],
    "type_mask": [1479, 2503, 3527, 4088],
    "base_mode": [1, 129, 0],
    "custom_mode": [6 << 16, (4 << 16) | (3 << 24), 4, 5],
    "type": [2, 18],
    "autopilot": [12, 3, 8],
}
# what the plant and the companion actually handle, drawn more often than the rest of the dialect
FOCUS = [
    mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_command_int_message,
    mavlink.MAVLink_set_position_target_local_ned_message,
    mavlink.MAVLink_set_mode_message,
    mavlink.MAVLink_heartbeat_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_command_ack_message,
    mavlink.MAVLink_statustext_message,
    mavlink.MAVLink_ping_message,
    mavlink.MAVLink_timesync_message,
    mavlink.MAVLink_param_set_message,
    mavlink.MAVLink_param_request_read_message,
    mavlink.MAVLink_mission_request_list_message,
]
ALL = sorted(mavlink.mavlink_map.values(), key=lambda c: c.msgname)


def _field(ftype: str, length: int, name: str):
    if ftype == "char":
        return st.binary(max_size=length).map(lambda b: b.replace(b"\x00", b"a"))
    if ftype in ("float", "double"):
        one = FLOATS if ftype == "float" else st.floats()
    else:
        lo, hi = INT_RANGES[ftype]
        special = [v for v in SPECIAL.get(name, ()) if lo <= v <= hi]
        one = st.one_of(st.integers(lo, hi), st.sampled_from(special)) if special else st.integers(lo, hi)
    return st.lists(one, min_size=length, max_size=length) if length else one


@st.composite
def messages(draw, classes=None):
    cls = draw(st.sampled_from(classes)) if classes else draw(st.one_of(st.sampled_from(FOCUS), st.sampled_from(ALL)))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = [draw(_field(t, lengths[n], n)) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


def packed(msg, sysid: int = 1, compid: int = 1) -> bytes | None:
    """MAVLink 2 bytes of `msg`, or None when the drawn values cannot be encoded."""
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    try:
        return bytes(msg.pack(enc))
    except Exception:
        return None


# -- TOML --
SCALARS = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(
        ["sinusoid", "hover", "constant", "sine", "tangent", "piecewise", "sign", "lemniscate", "waypoints"]
    ),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(
            st.sampled_from(list("abxyz")) | st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8),
            inner,
            max_size=4,
        ),
    ),
    max_leaves=12,
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """A small TOML writer: top-level keys, every nested table inline (enough for fuzzing)."""
    return "\n".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in doc.items()) + "\n"


def _paths(doc, prefix=()):
    for k, v in doc.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


@st.composite
def mutated(draw, base: dict, n_max: int = 3):
    """`base` with up to n_max edits: a value replaced, a key removed or an unknown key added."""
    import copy

    doc = copy.deepcopy(base)
    paths = list(_paths(doc))
    for _ in range(draw(st.integers(1, n_max))):
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent.get(k) if isinstance(parent, dict) else None
            if not isinstance(parent, dict):
                break
        if not isinstance(parent, dict):
            continue
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = draw(VALUES)
        elif action == "delete":
            parent.pop(path[-1], None)
        else:
            parent[draw(st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8))] = draw(VALUES)
    return doc


def load_base(path: Path) -> dict:
    with path.open("rb") as fh:
        return tomllib.load(fh)


# -- link garbage: what a noisy or hostile UDP port carries --
@st.composite
def bogus_frames(draw):
    """A start byte (MAVLink 2 or 1) with a random header and length, and fewer or more bytes than it says."""
    start = draw(st.sampled_from([0xFD, 0xFE]))
    header = draw(st.binary(min_size=2, max_size=9))
    return bytes([start]) + header + draw(st.binary(max_size=300))


@st.composite
def truncated_frames(draw):
    """A real frame of the dialect cut short (or with a flipped byte)."""
    buf = draw(st.builds(packed, messages()).filter(lambda b: b is not None and len(b) > 12))
    if draw(st.booleans()):
        return buf[: draw(st.integers(1, len(buf) - 1))]
    at = draw(st.integers(0, len(buf) - 1))
    return buf[:at] + bytes([buf[at] ^ draw(st.integers(1, 255))]) + buf[at + 1 :]


GARBAGE = st.lists(st.one_of(st.binary(max_size=200), bogus_frames(), truncated_frames()), min_size=1, max_size=4).map(
    b"".join
)
