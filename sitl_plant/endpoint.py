"""MAVLink 2 sockets of the plant: UDP links (PX4 SITL style) and a TCP server (ArduPilot SITL).

Wire facts (docs/mavlink.md):
- offboard/API link: bind UDP 14580+I, send to 127.0.0.1:14540+I until a peer speaks,
  then to whoever spoke last (garbage does not count as speaking); GCS link: bind 18570+I, send to 14550 (configurable).
- ArduPilot persona: TCP server on 5760+10*I (SERIAL0 of ArduPilot SITL); every
  connected client gets the stream.
Each peer address gets its own pymavlink parser (robust parsing: garbage and bad CRC come
back as BAD_DATA), so interleaved datagrams from two peers never corrupt each other.
Encoding uses one pymavlink MAVLink object per link (own sequence numbers).
"""

from __future__ import annotations

import os
import platform
import socket
import struct
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

MAX_PEERS = 16  # parsers kept per link (a fuzzer must not grow memory without bound)
MAX_DATAGRAM = 65535
# The kernel's arrival time of each datagram (SO_TIMESTAMPNS: a struct timespec, CLOCK_REALTIME, in
# the ancillary data). Python names neither constant; 35 is Linux's asm-generic value (x86_64, arm64),
# elsewhere the link goes without arrival times (a message then counts as arrived when it is read).
SO_TIMESTAMPNS = 35 if sys.platform == "linux" and platform.machine() in ("x86_64", "aarch64", "arm64") else None
TIMESPEC = struct.Struct("@qq")


class _Collect:
    """File-like sink so pymavlink's MAVLink.send() hands us the packed bytes."""

    def __init__(self):
        self.data = b""

    def write(self, buf: bytes) -> None:
        self.data = bytes(buf)


def make_parser(sysid: int = 1, compid: int = 1) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Collect(), srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps count 10 us units since 2015-01-01


def enable_signing(mav: mavlink.MAVLink, key: bytes, link_id: int, allow_unsigned) -> None:
    """Sign what `mav` encodes and check what it parses; refused frames come back as BAD_DATA
    "Invalid signature" (counted by the loop)."""
    import time

    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.link_id = link_id
    mav.signing.timestamp = int(max(time.time() - SIGNING_EPOCH_S, 0) * 100_000)


@dataclass
class Received:
    link: Link
    addr: object  # (host, port) for UDP, the socket for TCP
    msg: object  # a pymavlink message (may be BAD_DATA / UNKNOWN_n)
    arrived_mono_s: float | None = None  # the kernel's arrival time on time.monotonic()'s base, if known


class Link:
    """One MAVLink channel: encoding with its own sequence numbers, a parser per peer."""

    def __init__(self, name: str, sysid: int, compid: int):
        self.name = name
        self._enc = make_parser(sysid, compid)
        self._parsers: dict[object, mavlink.MAVLink] = {}
        self.sent = 0
        self.send_errors = 0
        self._signing = None  # (key, link_id, allow_unsigned) once set_signing() was called

    def set_signing(self, key: bytes, link_id: int, allow_unsigned) -> None:
        """MAVLink 2 signing on this link: outgoing frames signed, incoming ones checked."""
        self._signing = (key, link_id, allow_unsigned)
        enable_signing(self._enc, key, link_id, allow_unsigned)
        for mav in self._parsers.values():
            enable_signing(mav, key, link_id, allow_unsigned)

    def signing_counters(self) -> dict | None:
        if self._signing is None:
            return None
        # parsers of the current peers only (an evicted peer's counts go with it)
        keys = ("goodsig_count", "badsig_count", "unsigned_count", "reject_count")
        return {k: sum(getattr(m.signing, k) for m in self._parsers.values()) for k in keys}

    def encode(self, msg) -> bytes:
        self._enc.send(msg)
        return self._enc.file.data

    def _parse(self, addr, data: bytes) -> list:
        mav = self._parsers.get(addr)
        if mav is None:
            if len(self._parsers) >= MAX_PEERS:
                self._parsers.pop(next(iter(self._parsers)))
            mav = self._parsers[addr] = make_parser()
            if self._signing is not None:
                enable_signing(mav, *self._signing)
        try:
            return mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input even when robust
            mav.buf, mav.buf_index = bytearray(), 0
            return [mavlink.MAVLink_bad_data(bytearray(data[:32]), f"parser error: {exc}")]

    def fileno_list(self) -> list[socket.socket]:
        raise NotImplementedError

    def receive(self, ready) -> list[Received]:
        raise NotImplementedError

    def send(self, msg, addr=None) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpLink(Link):
    """Bound UDP socket; sends to the default target until a peer speaks, then to that peer."""

    def __init__(self, name: str, bind: tuple[str, int], target: tuple[str, int], sysid: int = 1, compid: int = 1):
        super().__init__(name, sysid, compid)
        self.bind_addr = bind
        self.target = target
        self.peer: tuple[str, int] | None = None
        self.sock: socket.socket | None = None
        self.stamped = False  # the kernel stamps each datagram's arrival (SO_TIMESTAMPNS)

    def open(self) -> UdpLink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.bind(self.bind_addr)
        sock.setblocking(False)
        if SO_TIMESTAMPNS is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.stamped = True
            except OSError:
                pass
        self.sock = sock
        return self

    def _recv(self, realtime_to_mono_s: float) -> tuple[bytes, object, float | None]:
        """One datagram, its sender and its arrival time (monotonic s) when the kernel stamped it."""
        if not self.stamped:
            data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            return data, addr, None
        data, ancillary, _, addr = self.sock.recvmsg(MAX_DATAGRAM, socket.CMSG_SPACE(TIMESPEC.size))
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= TIMESPEC.size:
                sec, nsec = TIMESPEC.unpack_from(payload)
                return data, addr, sec + nsec * 1e-9 + realtime_to_mono_s
        return data, addr, None

    def fileno_list(self):
        return [self.sock] if self.sock is not None else []

    def receive(self, ready) -> list[Received]:
        out: list[Received] = []
        if self.sock is None or self.sock not in ready:
            return out
        realtime_to_mono_s = time.monotonic() - time.time()  # the stamps are CLOCK_REALTIME: once per wake
        for _ in range(256):  # drain, bounded per wake
            try:
                data, addr, arrived = self._recv(realtime_to_mono_s)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfaced as ECONNREFUSED
                continue
            msgs = self._parse(addr, data)
            valid = [m for m in msgs if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_")]
            if valid and (self._signing is None or any(m.get_signed() for m in valid)):
                self.peer = addr  # only a peer that speaks MAVLink (signed, with a key) takes the stream over
            out.extend(Received(self, addr, m, arrived) for m in msgs)
        return out

    def send(self, msg, addr=None) -> None:
        if self.sock is None:
            return
        buf = self.encode(msg)
        try:
            self.sock.sendto(buf, addr or self.peer or self.target)
            self.sent += 1
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class TcpServerLink(Link):
    """TCP server (ArduPilot SITL SERIAL0 style): every connected client is a peer."""

    MAX_CLIENTS = 8
    MAX_PENDING = 1 << 20  # bytes queued for one client before it is dropped

    def __init__(self, name: str, bind: tuple[str, int], sysid: int = 1, compid: int = 1):
        super().__init__(name, sysid, compid)
        self.bind_addr = bind
        self.server: socket.socket | None = None
        self.clients: list[socket.socket] = []
        self._pending: dict[socket.socket, bytearray] = {}

    def open(self) -> TcpServerLink:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(self.bind_addr)
        srv.listen(4)
        srv.setblocking(False)
        self.server = srv
        return self

    def fileno_list(self):
        return ([self.server] if self.server is not None else []) + list(self.clients)

    def receive(self, ready) -> list[Received]:
        out: list[Received] = []
        if self.server is not None and self.server in ready:
            try:
                conn, _ = self.server.accept()
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if len(self.clients) >= self.MAX_CLIENTS:
                    conn.close()
                else:
                    self.clients.append(conn)
            except OSError:
                pass
        for conn in list(self.clients):
            if conn not in ready:
                continue
            try:
                data = conn.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(conn)
                continue
            out.extend(Received(self, conn, m) for m in self._parse(conn, data))
        return out

    def _drop(self, conn) -> None:
        if conn in self.clients:
            self.clients.remove(conn)
        self._parsers.pop(conn, None)
        self._pending.pop(conn, None)
        try:
            conn.close()
        except OSError:
            pass

    def send(self, msg, addr=None) -> None:
        buf = self.encode(msg)
        targets = [addr] if addr in self.clients else list(self.clients)
        for conn in targets:
            self._pending.setdefault(conn, bytearray()).extend(buf)
            self._flush(conn)

    def _flush(self, conn) -> None:
        """Write what the client's socket takes now; keep the rest (a byte stream must stay whole)."""
        data = self._pending.get(conn)
        if not data:
            return
        if len(data) > self.MAX_PENDING:  # a client that stopped reading: let it go
            self._drop(conn)
            return
        try:
            n = conn.send(data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop(conn)
            return
        del data[:n]
        if n:
            self.sent += 1

    def close(self) -> None:
        for conn in list(self.clients):
            self._drop(conn)
        if self.server is not None:
            self.server.close()
            self.server = None
