"""The UDP transport on real loopback sockets: each datagram parsed on its own, the source address on
every message, the link bound to the vehicle's address, the kernel's drops counted."""

from __future__ import annotations

import socket
import time

import pytest

from offboard.clock import FakeClock
from offboard.link.connection import MavlinkConnection
from offboard.link.session import VehicleSession
from offboard.ports import free_port
from tests.fakes import mavlink

PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)


def heartbeat(custom_mode=PX4_OFFBOARD, sysid=1, compid=1, seq_mav=None) -> bytes:
    enc = seq_mav or mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink_heartbeat_message(2, 12, 129 | 1, custom_mode, 4, 3).pack(enc)


def position(sysid=1) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(enc)


def bogus_frame(length: int = 255) -> bytes:
    """A MAVLink 2 start with a length longer than what follows: pymavlink's stream parser waits for it."""
    return bytes([0xFD, length, 0, 0, 7, 1, 1, 0, 0, 0]) + b"\x11\x22\x33"


class Vehicle:
    """A UDP socket playing the vehicle (or a spoofer) towards the companion's port."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = port

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.port))

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def received(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def link():
    port = free_port()
    conn = MavlinkConnection(f"udpin:127.0.0.1:{port}")
    conn.open()
    vehicle = Vehicle(port)
    yield conn, vehicle, port
    vehicle.close()
    conn.close()


def poll_until(conn, n: int, timeout_s: float = 1.0) -> list:
    out, end = [], time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        out += conn.poll()
        time.sleep(0.005)
    return out


def test_garbage_datagram_then_a_good_one(link):
    conn, vehicle, _ = link
    vehicle.send(bogus_frame())  # a false start: pymavlink's stream parser would wait for 267 bytes
    for mode in (1, 2, 3):
        vehicle.send(heartbeat(mode))
    msgs = poll_until(conn, 3)
    assert [m.custom_mode for m in msgs] == [1, 2, 3]
    assert conn.stats.garbage == 1 and conn.stats.received == 3
    assert all(m._peer_address == vehicle.address for m in msgs)


def test_garbage_inside_a_datagram_between_two_frames(link):
    conn, vehicle, _ = link
    # the false start's length covers the second frame: it must not swallow it
    vehicle.send(heartbeat(1) + bogus_frame(40) + b"\xfe\x09junk" + heartbeat(2) + position())
    msgs = poll_until(conn, 3)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT", "LOCAL_POSITION_NED"]
    assert [m.custom_mode for m in msgs[:2]] == [1, 2]
    assert conn.stats.garbage >= 2


def test_truncated_frame_costs_only_itself(link):
    conn, vehicle, _ = link
    vehicle.send(heartbeat(1) + position()[:-7])  # cut off: the datagram ends inside the frame
    vehicle.send(heartbeat(2))
    msgs = poll_until(conn, 2)
    assert [m.custom_mode for m in msgs] == [1, 2]
    assert conn.stats.garbage == 1


def test_a_bad_crc_resynchronises_on_the_next_start_byte(link):
    conn, vehicle, _ = link
    bad = bytearray(heartbeat(9))
    bad[1] += len(bad)  # a corrupt length that spans the next frame too: its CRC fails
    vehicle.send(bytes(bad) + heartbeat(2))
    msgs = poll_until(conn, 1)
    assert [m.custom_mode for m in msgs] == [2] and conn.stats.garbage == 1


def test_nothing_is_sent_before_the_vehicle_and_only_to_it_after(link):
    conn, vehicle, port = link
    clock = FakeClock()
    session = VehicleSession(conn, clock)
    spoofer = Vehicle(port)
    try:
        spoofer.send(heartbeat(sysid=9, compid=191))  # a GCS-like peer speaks first
        time.sleep(0.02)
        session.update()  # our heartbeat is due: there is no vehicle to send it to
        assert spoofer.received() == [] and session.target_system is None
        vehicle.send(heartbeat(PX4_OFFBOARD))
        time.sleep(0.02)
        session.update()
        assert session.target_system == 1 and session.vehicle_address == vehicle.address
        # the spoofer claims the vehicle's system, in AUTO.LOITER, from another port
        for _ in range(3):
            spoofer.send(heartbeat(PX4_AUTO_LOITER) + position())
        time.sleep(0.02)
        clock.advance(1.5)
        session.update()  # sends our heartbeat: to the vehicle only
        session.command(400, (1.0,))
        assert session.mode == "OFFBOARD"  # the spoofed AUTO.LOITER changed nothing
        assert session.peers.spoofed[spoofer.address] == 3  # datagrams, not messages
        assert session.peers.spoofed_summary() == [
            f"spoofed: 3 datagrams from 127.0.0.1:{spoofer.address[1]} claiming system 1"
        ]
        time.sleep(0.02)
        assert spoofer.received() == []
        dec = mavlink.MAVLink(None)
        kinds = {m.get_type() for data in vehicle.received() for m in dec.parse_buffer(data) or []}
        assert {"HEARTBEAT", "COMMAND_LONG"} <= kinds  # the vehicle hears us
    finally:
        spoofer.close()


def test_spoofed_heartbeats_do_not_keep_a_dead_vehicle_alive(link):
    conn, vehicle, port = link
    clock = FakeClock()
    session = VehicleSession(conn, clock)
    spoofer = Vehicle(port)
    try:
        vehicle.send(heartbeat())
        time.sleep(0.02)
        session.update()
        clock.advance(5.0)
        spoofer.send(heartbeat())
        time.sleep(0.02)
        session.update()
        assert session.heartbeat_age_s(clock.now()) == pytest.approx(5.0)
    finally:
        spoofer.close()


def test_kernel_drops_are_counted_when_the_buffer_overflows():
    port = free_port()
    logs = []
    with MavlinkConnection(f"udpin:127.0.0.1:{port}", rcvbuf_bytes=2048, log=logs.append) as conn:
        assert 0 < conn.stats.rcvbuf_bytes < 65536
        vehicle = Vehicle(port)
        for _ in range(400):  # flooded, not read
            vehicle.send(heartbeat())
        time.sleep(0.05)
        conn.poll()  # what fitted
        vehicle.send(heartbeat())  # the next datagram carries the kernel's drop counter
        time.sleep(0.05)
        conn.poll()
        vehicle.close()
        assert conn.stats.kernel_drops > 100
        assert any("kernel dropped" in text for text in logs)
    assert conn.stats.kernel_drops > 100 and conn.stats.rcvbuf_bytes > 0  # still there for the report


def test_a_large_buffer_is_asked_for():
    with MavlinkConnection(f"udpin:127.0.0.1:{free_port()}") as conn:
        assert conn.stats.rcvbuf_bytes >= 200_000  # at least the usual default: the request took


def test_garbage_never_reads_as_silence(link):
    """Every heartbeat behind a false start still refreshes the vehicle's heartbeat age."""
    conn, vehicle, _ = link
    clock = FakeClock()
    session = VehicleSession(conn, clock)
    for beat in range(10):
        vehicle.send(bogus_frame())
        vehicle.send(heartbeat())
        time.sleep(0.01)
        clock.advance(1.0)
        session.update()
        assert session.heartbeat_age_s(clock.now()) == 0.0, beat
    assert conn.stats.garbage == 10
