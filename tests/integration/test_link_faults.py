"""Hostile datagrams on the companion's listening port, between real processes over real UDP: a
spoofed vehicle HEARTBEAT from another socket changes nothing; garbage (random bytes, false starts
with bogus lengths, cut and corrupted frames) at 200 datagrams/s costs no heartbeat and no
tracking; and whoever sends us datagrams hears nothing back (only the vehicle's address is
answered)."""

from __future__ import annotations

import os
import random
import re
import socket
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from tests.conftest import wait_for  # noqa: E402
from tests.integration.faultkit import PX4_AUTO_LOITER, check_report, start_plant, start_run  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

DURATION = 20.0
_CLEAN: dict[str, float] = {}  # the clean flight's RMSE after 10 s, flown once per module


def garbage_datagram(rng: random.Random, enc) -> bytes:
    """Random bytes, a false start with a bogus length, or a real frame cut short / corrupted."""
    kind = rng.randrange(3)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 280))
    if kind == 1:
        start = rng.choice((0xFD, 0xFE))
        return bytes([start, rng.randrange(256)]) + rng.randbytes(rng.randrange(0, 60))
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 129, PX4_AUTO_LOITER, 4, 3).pack(enc)
    frame = bytearray(hb)
    if rng.random() < 0.5:
        return bytes(frame[: rng.randrange(1, len(frame))])
    frame[rng.randrange(len(frame))] ^= rng.randrange(1, 256)
    return bytes(frame)


class Injector:
    """A socket of its own sending to `port`: `rate_hz` garbage datagrams for `duration_s`, or spoofed
    heartbeats; it records every datagram it receives back."""

    def __init__(self, port: int, seed: int = 1, sysid: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        host, own_port = self.sock.getsockname()
        self.address = f"{host}:{own_port}"
        self.sock.settimeout(0.001)
        self.addr = ("127.0.0.1", port)
        self.rng = random.Random(seed)
        self.enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.sent = 0
        self.received = 0
        self._thread: threading.Thread | None = None

    def spoof_heartbeat(self) -> None:
        """One HEARTBEAT as the vehicle (its system id, component 1, PX4, armed) in AUTO.LOITER."""
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 129 + 16, PX4_AUTO_LOITER, 4, 3)
        self.sock.sendto(hb.pack(self.enc), self.addr)
        self.sent += 1

    def _drain(self) -> None:
        while True:
            try:
                self.sock.recv(65535)
                self.received += 1
            except (TimeoutError, BlockingIOError, OSError):
                return

    def garbage(self, rate_hz: float, duration_s: float) -> None:
        def run():
            end, period = time.monotonic() + duration_s, 1.0 / rate_hz
            next_s = time.monotonic()
            while next_s < end:
                self.sock.sendto(garbage_datagram(self.rng, self.enc), self.addr)
                self.sent += 1
                self._drain()
                next_s += period
                time.sleep(max(0.0, next_s - time.monotonic()))

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def finish(self, listen_s: float = 0.5) -> int:
        if self._thread is not None:
            self._thread.join(timeout=30)
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            self._drain()
            time.sleep(0.01)
        self.sock.close()
        return self.received


def fly(spawn, free_instance, tmp_path, name: str, during=None):
    """One flight with the companion listening (udpin) on its port; `during(port, sysid)` once it tracks
    (sysid: the vehicle's, as the companion found it)."""
    inst = free_instance()
    port = 14540 + inst
    plant, _truth = start_plant(spawn, inst, tmp_path, name=f"truth-{name}")
    run = start_run(spawn, f"udpin:127.0.0.1:{port}", tmp_path / name, "--telemetry", "off", duration=DURATION)
    assert wait_for(lambda: "at the start" in run.output() or run.popen.poll() is not None, 90), run.output()
    sysid = int(re.search(r"vehicle (\d+)/1 ", run.output()).group(1))
    extra = during(port, sysid) if during is not None else None
    rc = run.wait(timeout=120)
    out = run.output()
    r, _t, _err = check_report(tmp_path / name)
    plant.stop() if hasattr(plant, "stop") else None
    return rc, out, r, extra


PER_FLIGHT_SLACK = 1.25  # one flight against one clean flight: their spread on a loaded 2-core host


def clean_rmse(spawn, free_instance, tmp_path) -> float:
    if "rmse" not in _CLEAN:
        rc, out, r, _ = fly(spawn, free_instance, tmp_path, "clean")
        assert rc == 0, out[-3000:]
        _CLEAN["rmse"] = r["pos_rmse_after_10s_m"]
        print(f"clean flight: rmse after 10 s {_CLEAN['rmse']:.3f} m")
    return _CLEAN["rmse"]


def test_one_spoofed_heartbeat_mid_flight_changes_nothing(spawn, free_instance, tmp_path):
    clean = clean_rmse(spawn, free_instance, tmp_path)

    def spoof(port, sysid):
        time.sleep(3.0)  # tracking
        injector = Injector(port, sysid=sysid)
        injector.spoof_heartbeat()
        return injector

    rc, out, r, injector = fly(spawn, free_instance, tmp_path, "spoofed", spoof)
    received = injector.finish()
    link = r["link"]
    print(
        f"spoofed heartbeat: exit {rc}, rmse after 10 s {r['pos_rmse_after_10s_m']:.3f} m vs clean {clean:.3f} m; "
        f"spoofed datagrams counted {link.get('spoofed_datagrams')}; the spoofer received {received}"
    )
    assert rc == 0 and "scenario done" in out and "left OFFBOARD" not in out, out[-3000:]
    assert link["spoofed_datagrams"] == {injector.address: 1}
    assert f"spoofed: 1 datagrams from {injector.address} claiming system {r['link']['vehicle'].split('/')[0]}" in out
    assert received == 0
    assert r["pos_rmse_after_10s_m"] <= PER_FLIGHT_SLACK * clean


def test_garbage_at_200_per_second_stops_no_flight(spawn, free_instance, tmp_path):
    clean = clean_rmse(spawn, free_instance, tmp_path)
    figures = []
    for flight in range(5):

        def pollute(port, sysid, seed=flight):
            injector = Injector(port, seed=seed, sysid=sysid)
            injector.garbage(200.0, 10.0)
            return injector

        rc, out, r, injector = fly(spawn, free_instance, tmp_path, f"garbage-{flight}", pollute)
        received = injector.finish()
        rmse = r["pos_rmse_after_10s_m"]
        garbage = r["link"].get("garbage")
        figures.append((rc, rmse, injector.sent, garbage, received))
        print(
            f"garbage flight {flight}: exit {rc}, rmse after 10 s {rmse:.3f} m vs clean {clean:.3f} m, "
            f"{injector.sent} datagrams injected, {garbage} garbage counted, injector received {received}"
        )
        assert rc == 0 and "heartbeat lost" not in out and "scenario done" in out, out[-3000:]
        assert received == 0, "the companion answered a source that is not the vehicle"
        assert injector.sent > 1500 and garbage > 1000
        # one flight against one clean flight varies ~7 % on a quiet host: each within 25 %, the median within 10 %
        assert rmse <= PER_FLIGHT_SLACK * clean, figures
    assert sorted(f[1] for f in figures)[len(figures) // 2] <= 1.1 * clean, figures
