"""An independent little-endian CDR reader for the few ROS 2 messages the tests check.

Written from the OMG CDR rules (each primitive aligned to its size from the byte after the
4-byte encapsulation header; strings as uint32 length incl. NUL + bytes; sequences as uint32
count + elements) and the .msg definitions, sharing no code with `rosbags`, which writes them."""

from __future__ import annotations

import struct


class CdrReader:
    def __init__(self, data: bytes):
        if len(data) < 4 or data[:4] != b"\x00\x01\x00\x00":
            raise ValueError(f"not little-endian plain CDR: header {data[:4].hex()}")
        self.buf = memoryview(data)[4:]
        self.pos = 0

    def _take(self, fmt: str, size: int):
        self.pos += (-self.pos) % size
        value = struct.unpack_from("<" + fmt, self.buf, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return value

    def u32(self) -> int:
        return self._take("I", 4)[0]

    def i32(self) -> int:
        return self._take("i", 4)[0]

    def u8(self) -> int:
        return self._take("B", 1)[0]

    def f64s(self, n: int) -> tuple[float, ...]:
        return self._take(f"{n}d", 8)

    def string(self) -> str:
        n = self.u32()
        text = bytes(self.buf[self.pos : self.pos + n - 1]).decode()
        if self.buf[self.pos + n - 1] != 0:
            raise ValueError("string without NUL")
        self.pos += n
        return text

    def done(self) -> bool:
        return self.pos == len(self.buf)


def header(r: CdrReader) -> dict:
    sec, nsec = r.i32(), r.u32()
    return {"stamp_ns": sec * 1_000_000_000 + nsec, "frame_id": r.string()}


def _pose(r: CdrReader) -> dict:
    return {"position": r.f64s(3), "orientation": r.f64s(4)}


def odometry(data: bytes) -> dict:
    r = CdrReader(data)
    out = {"header": header(r), "child_frame_id": r.string(), "pose": _pose(r)}
    out["pose_covariance"] = r.f64s(36)
    out["linear"], out["angular"] = r.f64s(3), r.f64s(3)
    out["twist_covariance"] = r.f64s(36)
    assert r.done(), "trailing bytes after nav_msgs/Odometry"
    return out


def twist_stamped(data: bytes) -> dict:
    r = CdrReader(data)
    out = {"header": header(r), "linear": r.f64s(3), "angular": r.f64s(3)}
    assert r.done(), "trailing bytes after geometry_msgs/TwistStamped"
    return out


def vector3_stamped(data: bytes) -> dict:
    r = CdrReader(data)
    out = {"header": header(r), "vector": r.f64s(3)}
    assert r.done()
    return out


def path(data: bytes) -> dict:
    r = CdrReader(data)
    out = {"header": header(r), "poses": []}
    for _ in range(r.u32()):
        out["poses"].append({"header": header(r), **_pose(r)})
    assert r.done(), "trailing bytes after nav_msgs/Path"
    return out


def tf_message(data: bytes) -> list[dict]:
    r = CdrReader(data)
    out = []
    for _ in range(r.u32()):
        h = header(r)
        out.append({"header": h, "child_frame_id": r.string(), "translation": r.f64s(3), "rotation": r.f64s(4)})
    assert r.done()
    return out


def yaw_of(q) -> float:
    import math

    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
