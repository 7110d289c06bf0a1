"""The impairment relay over real loopback sockets: statistics with tolerances, never wall time."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from offboard.link.impair import Impairment, ImpairRelay, parse_host_port

N = 2000  # datagrams per statistics test: binomial sd of a 20% rate is ~0.9%, tolerances are ~4 sd


class Harness:
    """controller socket -> relay -> plant socket (an echo), all on loopback."""

    def __init__(self, imp: Impairment, seed: int = 1):
        self.plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.plant.bind(("127.0.0.1", 0))
        self.plant.settimeout(2.0)
        self.ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctrl.bind(("127.0.0.1", 0))
        self.ctrl.settimeout(2.0)
        for s in (self.plant, self.ctrl):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.relay = ImpairRelay(("127.0.0.1", 0), self.plant.getsockname(), imp, seed=seed).open()
        self.thread = threading.Thread(target=self.relay.run, kwargs={"poll_s": 0.01}, daemon=True)
        self.thread.start()

    def close(self):
        self.relay.request_stop()
        self.thread.join(5)
        self.relay.close()
        self.plant.close()
        self.ctrl.close()

    def collect(self, sock, quiet_s=0.3) -> list[bytes]:
        out = []
        sock.settimeout(quiet_s)
        while True:
            try:
                out.append(sock.recvfrom(65535)[0])
            except TimeoutError:
                return out

    def send_up(self, n: int, pace_every: int = 50):
        for i in range(n):
            self.ctrl.sendto(i.to_bytes(4, "big"), self.relay.listen_address)
            if i % pace_every == 0:
                time.sleep(0.002)  # keep the socket buffers from overflowing


@pytest.fixture
def harness():
    made = []

    def make(imp, seed=1):
        h = Harness(imp, seed)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def test_clean_relay_is_transparent_both_ways(harness):
    h = harness(Impairment())
    h.send_up(200)
    got = h.collect(h.plant)
    assert [int.from_bytes(d, "big") for d in got] == list(range(200))  # nothing lost, order kept
    # the plant replies to the relay's upstream address; the relay sends it back to the controller
    assert h.relay.controller == h.ctrl.getsockname()
    for i in range(50):
        h.plant.sendto(b"r" + bytes([i]), h.relay.upstream_address)
    back = h.collect(h.ctrl)
    assert back == [b"r" + bytes([i]) for i in range(50)]
    assert h.relay.up.forwarded == 200 and h.relay.down.forwarded == 50


def test_loss_rate(harness):
    h = harness(Impairment(loss=0.2), seed=7)
    h.send_up(N)
    got = h.collect(h.plant)
    assert h.relay.up.received == N  # loopback with paced sends loses nothing by itself
    assert h.relay.up.lost + len(got) == N
    assert len(got) / N == pytest.approx(0.8, abs=0.04)


def test_duplication_rate(harness):
    h = harness(Impairment(dup=0.1), seed=3)
    h.send_up(N)
    got = h.collect(h.plant)
    assert len(got) == N + h.relay.up.duplicated
    assert h.relay.up.duplicated / N == pytest.approx(0.1, abs=0.03)


def test_delay_holds_datagrams_back(harness):
    h = harness(Impairment(delay_ms=150))
    start = time.monotonic()
    h.ctrl.sendto(b"x", h.relay.listen_address)
    h.plant.settimeout(3)
    h.plant.recvfrom(100)
    # a lower bound only (a loaded machine can only make it later)
    assert time.monotonic() - start >= 0.14


def test_jitter_and_reorder_change_order_but_lose_nothing(harness):
    h = harness(Impairment(delay_ms=5, jitter_ms=4, reorder=0.1), seed=5)
    h.send_up(500, pace_every=5)
    got = [int.from_bytes(d, "big") for d in h.collect(h.plant, quiet_s=0.5)]
    assert sorted(got) == list(range(500))
    assert got != list(range(500))
    assert h.relay.up.reordered == pytest.approx(50, abs=25)


def test_garbage_is_injected_besides_the_real_datagrams(harness):
    h = harness(Impairment(garbage=0.25), seed=2)
    h.send_up(400)
    got = h.collect(h.plant)
    assert len(got) == 400 + h.relay.up.garbage
    assert h.relay.up.garbage == pytest.approx(100, abs=35)
    real = [d for d in got if len(d) == 4 and int.from_bytes(d, "big") < 400]
    assert len(real) >= 400


def test_bounded_queue_counts_overflow():
    relay = ImpairRelay(("127.0.0.1", 0), ("127.0.0.1", 9), Impairment(delay_ms=1000), max_queue=10)
    for _ in range(25):
        relay.schedule(relay._up, b"x", now_s=0.0)
    assert len(relay._up.queue) == 10 and relay.up.overflow == 15


def test_same_seed_same_pattern():
    def pattern(seed):
        r = ImpairRelay(("127.0.0.1", 0), ("127.0.0.1", 9), Impairment(loss=0.3, dup=0.2), seed=seed)
        for _ in range(300):
            r.schedule(r._up, b"x", 0.0)
        return r.up.lost, r.up.duplicated

    assert pattern(11) == pattern(11)
    assert pattern(11) != pattern(12)


@pytest.mark.parametrize("kwargs", [{"loss": 1.5}, {"dup": -0.1}, {"delay_ms": float("nan")}, {"jitter_ms": -1}])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ValueError):
        Impairment(**kwargs)


def test_parse_host_port():
    assert parse_host_port("127.0.0.1:14580") == ("127.0.0.1", 14580)
    for bad in ("14580", ":1", "h:99999", "h:x"):
        with pytest.raises(ValueError):
            parse_host_port(bad)


def test_cli_prints_summary_on_sigterm(tmp_path):
    import json
    import signal
    import subprocess
    import sys

    stats = tmp_path / "stats.json"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "offboard.cli",
            "impair",
            "--listen",
            f"127.0.0.1:{port}",
            "--forward",
            "127.0.0.1:9",
            "--loss",
            "0.5",
            "--stats",
            str(stats),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert "impair:" in line
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            for _ in range(100):
                c.sendto(b"x", ("127.0.0.1", port))
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    assert "controller->plant: received 100" in out
    data = json.loads(stats.read_text())
    assert data["controller->plant"]["received"] == 100
    assert data["controller->plant"]["lost"] + data["controller->plant"]["forwarded"] == 100


def test_paused_relay_passes_everything():
    relay = ImpairRelay(("127.0.0.1", 0), ("127.0.0.1", 9), Impairment(loss=1.0, delay_ms=500))
    relay.active = False
    for _ in range(20):
        relay.schedule(relay._up, b"x", now_s=0.0)
    assert relay.up.lost == 0 and len(relay._up.queue) == 20 and relay._up.queue[0].due_s == 0.0
    relay.active = True
    relay.schedule(relay._up, b"x", now_s=0.0)
    assert relay.up.lost == 1
