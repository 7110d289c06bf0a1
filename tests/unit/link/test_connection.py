"""connection: URL forms, and a real loopback UDP exchange (drain, garbage counted)."""

import socket

import pytest

from offboard.link.connection import LinkError, MavlinkConnection, parse_url
from offboard.ports import free_port
from tests.fakes import mavlink


@pytest.mark.parametrize(
    "url,device,baud",
    [
        ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14540", None),
        ("udpout:127.0.0.1:14580", "udpout:127.0.0.1:14580", None),
        ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", None),
        ("serial:/dev/ttyACM0:921600", "/dev/ttyACM0", 921600),
        ("/dev/ttyUSB0", "/dev/ttyUSB0", 57600),
    ],
)
def test_url_forms(url, device, baud):
    assert parse_url(url) == (device, baud)


@pytest.mark.parametrize("url", ["udp14540", "http://x", "udpin:0.0.0.0:", "tcp:host:99999"])
def test_bad_urls(url):
    with pytest.raises(ValueError):
        parse_url(url)


def test_constructor_does_no_io():
    conn = MavlinkConnection("udpin:127.0.0.1:1")  # port 1 would fail to bind as a user
    with pytest.raises(LinkError):
        conn.poll()


def test_loopback_drain_and_garbage():
    port = free_port()
    with MavlinkConnection(f"udpin:127.0.0.1:{port}") as conn:
        assert conn.poll() == []  # nothing waiting: returns at once
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for i in range(20):
            tx.sendto(mavlink.MAVLink_heartbeat_message(2, 12, 1, i, 3, 3).pack(enc), ("127.0.0.1", port))
        tx.sendto(b"\x00\x01garbage-not-mavlink\xff" * 3, ("127.0.0.1", port))
        import time

        time.sleep(0.05)
        msgs = conn.poll()
        assert [m.custom_mode for m in msgs] == list(range(20))
        assert conn.stats.garbage >= 1 and conn.stats.received == 20
        conn.tick(0.0)  # nothing is sent before the vehicle is locked
        conn.lock_peer(msgs[0]._peer_address)
        conn.tick(5.0)  # heartbeat goes to the vehicle locked
        tx.settimeout(1.0)
        data, _ = tx.recvfrom(512)
        dec = mavlink.MAVLink(None)
        hb = dec.parse_buffer(data)[0]
        assert hb.get_type() == "HEARTBEAT" and hb.get_srcComponent() == 191 and hb.type == 18
        tx.close()
