"""A MAVLink byte link: open, drain without blocking, send.

URL forms:
    udpin:HOST:PORT    listen on HOST:PORT (PX4 SITL's offboard link: `udpin:0.0.0.0:14540`);
                       nothing is sent until the session locks onto the vehicle's address
                       (`lock_peer`, from its first counted HEARTBEAT), then only to it.
    udpout:HOST:PORT   send to HOST:PORT from an ephemeral port (the peer replies there).
    tcp:HOST:PORT      connect to a TCP server (ArduPilot SITL: `tcp:127.0.0.1:5760`).
    serial:DEVICE[:BAUD] or a bare device path (`/dev/ttyACM0`), default 57600 baud.

Both UDP forms are a socket of our own (offboard/link/udp.py): one datagram parsed at a time,
each message stamped with the address it came from (`msg._peer_address`) and the number of its
datagram (`msg._datagram`). TCP and serial go through pymavlink's mavutil.

The companion identifies itself as source_system (default 1) / component 191
(MAV_COMP_ID_ONBOARD_COMPUTER) and sends its own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER)
once per heartbeat period from `tick()`. The constructor does no I/O.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from flightspec.signing import allow_unsigned  # noqa: E402
from offboard.link import udp  # noqa: E402
from offboard.link.codec import MAV_COMP_ID_ONBOARD_COMPUTER, build_heartbeat  # noqa: E402

DEFAULT_BAUD = 57600
URL_PREFIXES = ("udpin:", "udpout:", "tcp:", "serial:")


class LinkError(RuntimeError):
    """The link cannot be opened or has failed."""


@dataclass(frozen=True)
class LinkStats:
    received: int
    garbage: int  # BAD_DATA frames (noise, bad CRC, bad signature)
    sent: int
    send_errors: int
    kernel_drops: int = 0  # UDP: datagrams the kernel dropped, its receive buffer full (Linux)
    rcvbuf_bytes: int = 0  # UDP: the receive buffer the kernel granted


def parse_url(url: str) -> tuple[str, int | None]:
    """-> (pymavlink device string, baud or None); raises ValueError for an unknown form."""
    if url.startswith(("udpin:", "udpout:", "tcp:")):
        host_port = url.split(":", 1)[1]
        host, _, port = host_port.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"{url!r}: expected {url.split(':')[0]}:HOST:PORT")
        return url, None
    if url.startswith("serial:") or url.startswith("/") or url.upper().startswith("COM"):
        dev = url[len("serial:") :] if url.startswith("serial:") else url
        head, _, tail = dev.rpartition(":")
        if head and tail.isdigit():
            return head, int(tail)
        if not dev:
            raise ValueError(f"{url!r}: expected serial:DEVICE[:BAUD]")
        return dev, DEFAULT_BAUD
    raise ValueError(
        f"{url!r}: unknown link URL; use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or serial:DEVICE[:BAUD]"
    )


class MavlinkConnection:
    def __init__(
        self,
        url: str,
        source_system: int = 1,
        source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        heartbeat_period_s: float = 1.0,
        max_drain: int = 5000,
        signing_key: bytes | None = None,
        rcvbuf_bytes: int = udp.RCVBUF_BYTES,
        log=None,
    ):
        self.url = url
        self.device, self.baud = parse_url(url)
        self.source_system = source_system
        self.source_component = source_component
        self.heartbeat_period_s = heartbeat_period_s
        self.max_drain = max_drain
        self.signing_key = signing_key  # MAVLink 2: sign what we send, refuse unsigned (HEARTBEAT excepted)
        self.rcvbuf_bytes = rcvbuf_bytes  # UDP: the receive buffer asked for
        self.log = log or (lambda text: None)
        self._drops_logged = 0
        self._closed_stats: LinkStats | None = None
        self._conn = None
        self.peer_closed = False  # a stream link (TCP) was closed by the vehicle
        self._next_heartbeat_s = None
        self._received = self._garbage = self._sent = self._send_errors = 0
        self._datagrams = 0  # UDP: datagrams read; each message carries the number of its own

    # -- lifetime --
    def open(self) -> MavlinkConnection:
        if self._conn is not None:
            return self
        kwargs = dict(
            source_system=self.source_system, source_component=self.source_component, autoreconnect=False, retries=0
        )
        if self.baud is not None:
            kwargs["baud"] = self.baud
        try:
            if self.is_udp:
                self._conn = udp.open_udp(self.url, self.source_system, self.source_component, self.rcvbuf_bytes)
                self.log(
                    f"link: UDP receive buffer {self._conn.link.granted_rcvbuf} bytes granted "
                    f"({self.rcvbuf_bytes} asked)"
                )
            else:
                self._conn = mavutil.mavlink_connection(self.device, **kwargs)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.url}: {exc}") from exc
        if self.signing_key is not None:
            _setup_signing(self._conn.mav, self.signing_key)
        if hasattr(self._conn, "handle_eof"):
            # mavtcp prints on every read after the peer closed; record it once instead
            self._conn.handle_eof = self._on_peer_closed
            self._conn.handle_disconnect = self._on_peer_closed
        return self

    @property
    def is_udp(self) -> bool:
        return self.url.startswith(("udpin:", "udpout:"))

    def lock_peer(self, address) -> None:
        """UDP: the vehicle is at `address`; a listening link sends only there from now on."""
        if self.is_udp and self._conn is not None:
            self._conn.link.lock(address)

    def _on_peer_closed(self) -> None:
        self.peer_closed = True

    def close(self) -> None:
        if self._conn is not None:
            self._closed_stats = self.stats  # the report is written after the link is closed
            try:
                self._conn.close()
            finally:
                self._conn = None

    def __enter__(self) -> MavlinkConnection:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- traffic --
    def poll(self) -> list:
        """Every message waiting now (never blocks); BAD_DATA is counted, not returned.
        A dead peer shows as silence (and `peer_closed` on TCP), never as an exception."""
        conn = self._require()
        if self.is_udp:
            return self._poll_udp(conn)
        out = []
        for _ in range(self.max_drain):
            try:
                msg = conn.recv_msg()
            except OSError:
                # connection reset: the heartbeat timeout will report the loss
                self.peer_closed = True
                break
            if msg is None:
                break
            if self._counts(msg):
                out.append(msg)
        return out

    def _counts(self, msg) -> bool:
        """BAD_DATA and untrusted unknown ids are garbage; the rest is received."""
        if msg.get_type() == "BAD_DATA" or (msg.get_type().startswith("UNKNOWN_") and not self._trust_unknown(msg)):
            self._garbage += 1
            return False
        self._received += 1
        return True

    def _poll_udp(self, conn) -> list:
        """Each datagram parsed on its own; every message carries its datagram's source and number."""
        out = []
        for _ in range(self.max_drain):
            try:
                got = conn.link.receive()
            except OSError:
                break  # an ICMP error from an earlier send: nothing to read now
            if got is None:
                break
            data, address = got
            self._datagrams += 1
            msgs, garbage = udp.datagram_parser(conn).parse(data)
            self._garbage += garbage
            for msg in msgs:
                if self._counts(msg):
                    msg._peer_address = address
                    msg._datagram = self._datagrams
                    out.append(msg)
        drops = conn.link.kernel_drops
        if drops > self._drops_logged:
            self.log(
                f"warning: link fault: the kernel dropped {drops - self._drops_logged} datagrams (receive "
                f"buffer full: the process did not read in time; {drops} in all)"
            )
            self._drops_logged = drops
        return out

    def _trust_unknown(self, msg) -> bool:
        """pymavlink checks neither CRC nor signature of ids it does not know (PX4's EVENT, CURRENT_MODE):
        on a signed link such a frame counts only with a valid signature (the codec checks the CRC)."""
        if self.signing_key is None:
            return True
        frame = bytearray(getattr(msg, "data", b""))
        if len(frame) < 10 + 2 + 13 or frame[0] != 0xFD or not frame[2] & 0x01:  # MAVLINK_IFLAG_SIGNED
            return False
        try:
            ok = bool(self._conn.mav.check_signature(frame, frame[5], frame[6]))
        except Exception:  # noqa: BLE001 - a malformed frame is garbage, whatever pymavlink raises
            return False
        msg._signed = ok
        return ok

    def send(self, msg) -> None:
        conn = self._require()
        try:
            conn.mav.send(msg)
            self._sent += 1
        except OSError:
            self._send_errors += 1  # a datagram lost on send is like one lost on the wire

    def tick(self, now_s: float) -> None:
        """Send the companion's HEARTBEAT when due (1 Hz on the loop clock)."""
        if self._next_heartbeat_s is None or now_s >= self._next_heartbeat_s:
            self.send(build_heartbeat())
            self._next_heartbeat_s = now_s + self.heartbeat_period_s

    @property
    def stats(self) -> LinkStats:
        if self._conn is None and self._closed_stats is not None:
            return self._closed_stats
        link = getattr(self._conn, "link", None)
        drops, rcvbuf = (link.kernel_drops, link.granted_rcvbuf) if link is not None else (0, 0)
        return LinkStats(self._received, self._garbage, self._sent, self._send_errors, drops, rcvbuf)

    def _require(self):
        if self._conn is None:
            raise LinkError(f"{self.url}: link not open")
        return self._conn


def _setup_signing(mav, key: bytes) -> None:
    """As pymavlink's mavfile.setup_signing: sign what we send, accept unsigned only as allow_unsigned says."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.link_id = 0
    epoch_offset = 1420070400  # the signing timestamp counts 10 us units since 1 January 2015
    mav.signing.timestamp = int((max(time.time(), epoch_offset) - epoch_offset) * 100 * 1000)
