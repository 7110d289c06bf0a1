"""A UDP relay that impairs a MAVLink link on purpose: loss, delay, jitter, duplication,
reordering and injected garbage, in both directions, seeded.

    controller --udpout--> [listen]  relay  [upstream socket] --> forward (the plant)
    controller <---------- [listen]  relay  [upstream socket] <-- the plant's replies

The relay learns the controller's address from the first datagram it receives on the
listen socket (and follows it if it changes: a restarted controller is picked up), forwards
every datagram to the forward address from its own ephemeral socket, and sends what comes
back on that socket to the controller. Nothing is parsed: the relay impairs datagrams, not
MAVLink frames, so it works for any UDP protocol.

Per datagram and direction, in this order: dropped with probability `loss`; otherwise
scheduled `delay_ms` + uniform(-`jitter_ms`, +`jitter_ms`) later (never earlier than now);
with probability `reorder` held back a further `reorder_hold_ms` so that later datagrams
overtake it; with probability `dup` sent twice; with probability `garbage` preceded by a
random datagram (1-64 random bytes, a fair share starting with MAVLink's 0xFD/0xFE magic).
While `active` is False datagrams pass untouched (and are still counted as received and
forwarded). Each direction has a bounded queue (`max_queue` datagrams in flight); a datagram that
finds it full is dropped and counted as `overflow`. The constructor does no I/O.
"""

from __future__ import annotations

import heapq
import math
import random
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass, field

MAX_DATAGRAM = 65535
MAVLINK_MAGIC = (0xFD, 0xFE)


@dataclass(frozen=True)
class Impairment:
    loss: float = 0.0  # probability a datagram is dropped
    delay_ms: float = 0.0  # fixed one-way delay added
    jitter_ms: float = 0.0  # +- uniform spread around the delay
    dup: float = 0.0  # probability a datagram is sent twice
    reorder: float = 0.0  # probability a datagram is held back so later ones overtake it
    garbage: float = 0.0  # probability a random datagram is injected before this one
    reorder_hold_ms: float = 20.0

    def __post_init__(self):
        for name in ("loss", "dup", "reorder", "garbage"):
            p = getattr(self, name)
            if not (isinstance(p, (int, float)) and math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ValueError(f"{name}: a probability within 0-1 is needed, got {p!r}")
        for name in ("delay_ms", "jitter_ms", "reorder_hold_ms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 60_000):
                raise ValueError(f"{name}: milliseconds within 0-60000 are needed, got {v!r}")

    def describe(self) -> str:
        return (
            f"loss {self.loss:.0%}, delay {self.delay_ms:g} ms +- {self.jitter_ms:g} ms, dup {self.dup:.0%}, "
            f"reorder {self.reorder:.0%}, garbage {self.garbage:.0%}"
        )


@dataclass
class DirectionCounters:
    received: int = 0  # datagrams that arrived at the relay
    forwarded: int = 0  # datagrams sent on (duplicates included, garbage not)
    lost: int = 0  # dropped on purpose (loss)
    duplicated: int = 0
    reordered: int = 0
    garbage: int = 0  # random datagrams injected
    overflow: int = 0  # dropped because the queue was full
    no_destination: int = 0  # replies before the controller was known
    send_errors: int = 0


@dataclass(order=True)
class _Pending:
    due_s: float
    seq: int
    data: bytes = field(compare=False)
    original: bool = field(compare=False, default=True)  # False for injected garbage


class _Direction:
    def __init__(self, name: str, rng: random.Random, max_queue: int):
        self.name = name
        self.rng = rng
        self.max_queue = max_queue
        self.counters = DirectionCounters()
        self.queue: list[_Pending] = []


class ImpairRelay:
    """Relay between `listen` (the controller's side) and `forward` (the plant's side)."""

    def __init__(
        self,
        listen: tuple[str, int],
        forward: tuple[str, int],
        impairment: Impairment = Impairment(),
        seed: int = 0,
        max_queue: int = 4096,
        clock=time.monotonic,
    ):
        if max_queue < 1:
            raise ValueError(f"max_queue must be >= 1, got {max_queue}")
        self.listen = listen
        self.forward = forward
        self.impairment = impairment
        self.seed = seed
        self._clock = clock
        # one generator per direction so that each direction's pattern is reproducible by itself
        self._up = _Direction("controller->plant", random.Random(f"{seed}:up"), max_queue)
        self._down = _Direction("plant->controller", random.Random(f"{seed}:down"), max_queue)
        self._controller: tuple[str, int] | None = None
        self._listen_sock: socket.socket | None = None
        self._upstream_sock: socket.socket | None = None
        self._seq = 0
        self._stop = threading.Event()
        self.active = True  # False: relay transparently (toggled by `offboard impair` on SIGUSR1)

    # -- lifetime --
    def open(self) -> ImpairRelay:
        if self._listen_sock is not None:
            return self
        listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            listen.bind(self.listen)
            upstream.bind((self.listen[0], 0))
        except OSError:
            listen.close()
            upstream.close()
            raise
        for s in (listen, upstream):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._listen_sock, self._upstream_sock = listen, upstream
        return self

    def close(self) -> None:
        for s in (self._listen_sock, self._upstream_sock):
            if s is not None:
                s.close()
        self._listen_sock = self._upstream_sock = None

    def __enter__(self) -> ImpairRelay:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def listen_address(self) -> tuple[str, int]:
        return self._listen_sock.getsockname()

    @property
    def upstream_address(self) -> tuple[str, int]:
        return self._upstream_sock.getsockname()

    @property
    def controller(self) -> tuple[str, int] | None:
        return self._controller

    def request_stop(self) -> None:
        """Thread- and signal-safe: `run()` returns within one poll period."""
        self._stop.set()

    # -- the relay --
    def run(self, duration_s: float | None = None, poll_s: float = 0.05) -> None:
        """Relay until `request_stop()` (or `duration_s`); datagrams still queued are discarded."""
        end = None if duration_s is None else self._clock() + duration_s
        socks = [self._listen_sock, self._upstream_sock]
        while not self._stop.is_set():
            now = self._clock()
            if end is not None and now >= end:
                break
            timeout = poll_s
            for d in (self._up, self._down):
                if d.queue:
                    timeout = min(timeout, max(0.0, d.queue[0].due_s - now))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except InterruptedError:
                ready = []
            if self._listen_sock in ready:
                self._drain(self._listen_sock, self._up, from_controller=True)
            if self._upstream_sock in ready:
                self._drain(self._upstream_sock, self._down, from_controller=False)
            self._flush(self._clock())

    def _drain(self, sock: socket.socket, direction: _Direction, from_controller: bool) -> None:
        for _ in range(512):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from a dead peer: keep going
                continue
            if from_controller:
                self._controller = addr
            direction.counters.received += 1
            self.schedule(direction, data, self._clock())

    def schedule(self, direction: _Direction, data: bytes, now_s: float) -> None:
        """Apply the impairment to one datagram (public for tests with a fake clock)."""
        imp, rng, c = self.impairment, direction.rng, direction.counters
        if not self.active:
            self._push(direction, now_s, data, original=True)
            return
        if imp.loss and rng.random() < imp.loss:
            c.lost += 1
            return
        delay_s = imp.delay_ms / 1e3
        if imp.jitter_ms:
            delay_s += rng.uniform(-imp.jitter_ms, imp.jitter_ms) / 1e3
        if imp.reorder and rng.random() < imp.reorder:
            delay_s += imp.reorder_hold_ms / 1e3
            c.reordered += 1
        due = now_s + max(0.0, delay_s)
        if imp.garbage and rng.random() < imp.garbage:
            self._push(direction, due, _garbage(rng), original=False)
        copies = 2 if imp.dup and rng.random() < imp.dup else 1
        if copies == 2:
            c.duplicated += 1
        for _ in range(copies):
            self._push(direction, due, data, original=True)

    def _push(self, direction: _Direction, due: float, data: bytes, original: bool) -> None:
        if len(direction.queue) >= direction.max_queue:
            direction.counters.overflow += 1
            return
        self._seq += 1
        heapq.heappush(direction.queue, _Pending(due, self._seq, data, original))

    def _flush(self, now_s: float) -> None:
        for direction, sock, dest in (
            (self._up, self._upstream_sock, self.forward),
            (self._down, self._listen_sock, self._controller),
        ):
            q, c = direction.queue, direction.counters
            while q and q[0].due_s <= now_s:
                item = heapq.heappop(q)
                if dest is None:
                    c.no_destination += 1
                    continue
                try:
                    sock.sendto(item.data, dest)
                except OSError:
                    c.send_errors += 1
                    continue
                if item.original:
                    c.forwarded += 1
                else:
                    c.garbage += 1

    # -- what it did --
    def counters(self) -> dict:
        return {
            "impairment": asdict(self.impairment),
            "seed": self.seed,
            self._up.name: asdict(self._up.counters),
            self._down.name: asdict(self._down.counters),
            "queued_at_exit": {self._up.name: len(self._up.queue), self._down.name: len(self._down.queue)},
        }

    def summary(self) -> str:
        lines = [f"impair: {self.impairment.describe()}, seed {self.seed}"]
        for d in (self._up, self._down):
            c = d.counters
            lines.append(
                f"  {d.name}: received {c.received}, forwarded {c.forwarded}, lost {c.lost}, "
                f"duplicated {c.duplicated}, reordered {c.reordered}, garbage {c.garbage}, "
                f"overflow {c.overflow}, no destination {c.no_destination}, send errors {c.send_errors}"
            )
        return "\n".join(lines)

    @property
    def up(self) -> DirectionCounters:
        return self._up.counters

    @property
    def down(self) -> DirectionCounters:
        return self._down.counters


def _garbage(rng: random.Random) -> bytes:
    n = rng.randint(1, 64)
    data = bytearray(rng.getrandbits(8) for _ in range(n))
    if rng.random() < 0.5:
        data[0] = rng.choice(MAVLINK_MAGIC)  # a false start byte: the hard case for a parser
    return bytes(data)


def parse_host_port(text: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); raises ValueError."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"{text!r}: expected HOST:PORT")
    return host, int(port)
