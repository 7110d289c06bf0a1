"""Bad input at sitl-plant's endpoint: counted, dropped, announced once per kind, never a crash.

Includes the bounded hypothesis fuzz: random bytes and random well-formed messages,
after which the plant still answers and its state is finite."""

from __future__ import annotations

import json
import math
import os
import re
import socket
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.integration.mavclient import FRAME_BODY_NED, MASK_VEL_YAWRATE, Client, start_plant

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

pytestmark = pytest.mark.integration


def _encoder(sysid=7, compid=191):
    class Sink:
        data = b""

        def write(self, b):
            Sink.data = bytes(b)

    mav = mavlink.MAVLink(Sink(), srcSystem=sysid, srcComponent=compid)
    return mav, Sink


def _pack(mav, sink, msg) -> bytes:
    mav.send(msg)
    return sink.data


def _summary(output: str) -> dict:
    m = re.search(r"sitl-plant counters: (\{.*\})", output)
    assert m, output
    return json.loads(m.group(1))


@pytest.fixture
def plant(spawn, free_instance):
    inst = free_instance()
    client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=7, compid=191)
    proc = start_plant(spawn, inst, "--no-disturbance")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert client.wait_heartbeat(10) is not None, proc.output()
        yield proc, client, sock, ("127.0.0.1", 14580 + inst)
    finally:
        sock.close()
        client.close()


def _still_answers(client: Client) -> None:
    t0 = time.monotonic()
    client.conn.mav.ping_send(123456, 77, 0, 0)
    assert client.wait(lambda m: m.get_type() == "PING" and m.seq == 77, 3, since=t0), "no PING reply"
    ack = client.command(512, 32)  # REQUEST_MESSAGE LOCAL_POSITION_NED
    assert ack is not None and ack.result == 0
    lp = client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 3, since=t0)
    assert lp is not None and all(math.isfinite(v) for v in (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz))


def test_bad_input_counted_dropped_announced_once(plant):
    proc, client, sock, addr = plant
    mav, sink = _encoder()
    good = _pack(mav, sink, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    unknown = bytes([0xFD, 0, 0, 0, 0, 7, 191]) + struct.pack("<I", 0xABCDE)[:3] + b"\x00\x00"
    t0 = time.monotonic()
    for _ in range(3):
        sock.sendto(b"hello, not mavlink" * 3, addr)
        sock.sendto(bad_crc, addr)
        sock.sendto(unknown, addr)
        client.send_setpoint(FRAME_BODY_NED, MASK_VEL_YAWRATE, math.nan, 0, 0)  # NaN
        client.send_setpoint(FRAME_BODY_NED, MASK_VEL_YAWRATE, 0, math.inf, 0)  # inf
        client.send_setpoint(FRAME_BODY_NED, MASK_VEL_YAWRATE, 1e6, 0, 0)  # absurd
        client.send_setpoint(12, MASK_VEL_YAWRATE, 1, 0, 0)  # frame PX4 refuses
        client.send_setpoint(FRAME_BODY_NED, MASK_VEL_YAWRATE, 1, 0, 0, target=(9, 1))  # not us
        client.conn.mav.command_long_send(9, 1, 400, 0, 1, *[math.nan] * 6)  # not us
    time.sleep(0.5)
    # none of those setpoints counts as a stream: OFFBOARD is taken while disarmed (as real PX4), arming is
    # refused; the misaddressed ARM was never answered
    assert not [m for _, m in client.since(t0, "COMMAND_ACK") if m.command == 400]
    assert client.command(176, 1, 6, 0).result == 0
    assert client.command(400, 1).result == 1  # TEMPORARILY_REJECTED
    texts = [m.text for _, m in client.since(t0, "STATUSTEXT")]
    for kind in ("garbage", "bad_crc", "unknown_msg", "nan_setpoint", "absurd_setpoint", "bad_frame", "wrong_target"):
        assert sum(t.startswith(f"Dropped {kind}") for t in texts) == 1, (kind, texts)
    _still_answers(client)
    proc.stop()
    summary = _summary(proc.log_path.read_text(errors="replace"))
    f = summary["faults"]
    assert (f["garbage"], f["bad_crc"], f["unknown_msg"]) == (3, 3, 3)
    assert (f["nan_setpoint"], f["absurd_setpoint"], f["bad_frame"], f["wrong_target"]) == (6, 3, 3, 6)
    assert summary["state_finite"]


FLOATS = st.one_of(st.floats(width=32), st.sampled_from([0.0, 1.0, -1.0, 6.0, 21196.0, 129.0, 2.5, 1e9]))
INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-32768, 32767),
    "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
HANDLED = [
    mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_command_int_message,
    mavlink.MAVLink_set_position_target_local_ned_message,
    mavlink.MAVLink_set_mode_message,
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
        special = {
            "command": [400, 176, 22, 21, 20, 511, 512, 520, 410],
            "target_system": [0, 1],
            "target_component": [0, 1],
            "coordinate_frame": [1, 7, 8, 9],
            "type_mask": [1479, 2503, 3527, 4088],
        }
        one = st.one_of(st.integers(lo, hi), st.sampled_from(special[name])) if name in special else st.integers(lo, hi)
    return st.lists(one, min_size=length, max_size=length) if length else one


@st.composite
def messages(draw):
    cls = draw(st.one_of(st.sampled_from(HANDLED), st.sampled_from(ALL)))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = [draw(_field(t, lengths[n], n)) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


def test_fuzz_random_bytes_and_messages(plant):
    proc, client, sock, addr = plant
    mav, sink = _encoder(sysid=33, compid=44)
    sent = {"bytes": 0, "msgs": 0}

    @settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(st.binary(min_size=0, max_size=400))
    def throw_bytes(data):
        sock.sendto(data, addr)
        sent["bytes"] += 1

    @settings(max_examples=400, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(messages(), st.booleans())
    def throw_message(msg, mavlink1):
        try:
            mav.send(msg, force_mavlink1=mavlink1 and msg.id < 256)
        except (struct.error, OverflowError, ValueError, TypeError):
            return  # not encodable: nothing to send
        sock.sendto(sink.data, addr)
        sent["msgs"] += 1
        if sent["msgs"] % 50 == 0:
            time.sleep(0.02)  # let the plant drain its socket

    throw_bytes()
    throw_message()
    time.sleep(0.5)
    assert proc.popen.poll() is None, proc.output()
    assert sent["bytes"] > 100 and sent["msgs"] > 100
    _still_answers(client)
    proc.stop()
    summary = _summary(proc.log_path.read_text(errors="replace"))
    print("fuzz:", sent, summary["faults"], summary["ignored"])
    assert summary["state_finite"] and summary["received"] >= sent["msgs"] // 2
    assert summary["faults"]["handler_error"] == 0  # every message was handled or dropped by design
