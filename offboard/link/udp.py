"""MAVLink over UDP, one datagram at a time: a socket of our own for `udpin:` and `udpout:` links.

Every datagram is read with one `recvmsg` and parsed on its own, so each message carries the exact
address it came from, and a corrupt, truncated or bogus frame costs at most itself:

- a frame starts at a start byte (0xFD MAVLink 2, 0xFE MAVLink 1); its length comes from its header;
- a frame that does not fit in what is left of the datagram, fails its CRC or has flags MAVLink 2
  does not define is garbage: the scan resynchronises on the next start byte after its first byte
  (pymavlink's stream parser would consume the bogus length and with it the good frames inside);
- a well-formed frame whose signature is refused is garbage, and skipped whole;
- a frame of an id pymavlink does not know (its CRC cannot be checked here; PX4's EVENT and
  CURRENT_MODE are checked by the codec) is accepted only when no checkable good frame starts
  inside it, so an unknown id in noise cannot swallow the real frames that follow;
- the next datagram starts clean: nothing of one datagram is carried into the next.

The receive buffer is enlarged (SO_RCVBUF, 4 MiB asked; `granted_rcvbuf` is what the kernel gave)
and, on Linux, the kernel's count of datagrams it dropped because the buffer was full comes with
every datagram (SO_RXQ_OVFL) and is kept as `kernel_drops`.

A listening link sends nothing until `lock(address)` names the vehicle, and then only to it; a
`udpout:` link sends to its configured address. No I/O in the constructor.
"""

from __future__ import annotations

import socket
import struct

from offboard.link import codec

RCVBUF_BYTES = 4 << 20
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux
START_BYTES = (0xFD, 0xFE)
_CMSG_SPACE = socket.CMSG_SPACE(4) if hasattr(socket, "CMSG_SPACE") else 0
MAX_DATAGRAM = 65535


class UdpLink:
    """The socket: `listen` binds HOST:PORT and answers only the locked vehicle; otherwise it sends to HOST:PORT."""

    def __init__(self, host: str, port: int, listen: bool, rcvbuf_bytes: int = RCVBUF_BYTES):
        self.host, self.port, self.listen = host, port, listen
        self.rcvbuf_bytes = rcvbuf_bytes
        self.sock: socket.socket | None = None
        self.peer: tuple[str, int] | None = None if listen else (host, port)
        self.granted_rcvbuf = 0
        self.kernel_drops = 0  # the kernel's cumulative count for this socket
        self.unsent = 0  # datagrams not sent because no vehicle was locked yet

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.rcvbuf_bytes)
            self.granted_rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError:
                pass  # not Linux: drops stay uncounted
            if self.listen:
                sock.bind((self.host, self.port))
            else:
                sock.bind(("0.0.0.0", 0))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self.sock = sock

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def lock(self, address: tuple[str, int]) -> None:
        """The vehicle: a listening link sends only there from now on."""
        if self.listen and address is not None:
            self.peer = (address[0], int(address[1]))

    def receive(self) -> tuple[bytes, tuple[str, int]] | None:
        """One datagram and its source, or None when none is waiting."""
        try:
            data, ancdata, _flags, addr = self.sock.recvmsg(MAX_DATAGRAM, _CMSG_SPACE)
        except (BlockingIOError, InterruptedError):
            return None
        for level, kind, payload in ancdata:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(payload) >= 4:
                self.kernel_drops = max(self.kernel_drops, struct.unpack("=I", payload[:4])[0])
        return data, (addr[0], int(addr[1]))

    def write(self, buf: bytes) -> None:
        """pymavlink's MAVLink.send writes here."""
        if self.peer is None:
            self.unsent += 1
            return
        self.sock.sendto(bytes(buf), self.peer)


class _Shim:
    """What the connection reads of a pymavlink mavfile: its MAVLink object, and close()."""

    def __init__(self, link: UdpLink, mav):
        self.link = link
        self.mav = mav

    def close(self) -> None:
        self.link.close()


def frame_length(data: bytes, i: int) -> int | None:
    """The whole length of the frame whose start byte is at i, or None when its header is cut off."""
    left = len(data) - i
    if data[i] == 0xFD:
        if left < codec.MAVLINK2_HEADER_LEN:
            return None
        signed = codec.MAVLINK2_SIGNATURE_LEN if data[i + 2] & 0x01 else 0
        return codec.MAVLINK2_HEADER_LEN + data[i + 1] + 2 + signed
    if left < 6:
        return None
    return 6 + data[i + 1] + 2


def _next_start(data: bytes, i: int) -> int:
    """The index of the first start byte at or after i, or len(data)."""
    found = [j for j in (data.find(b"\xfd", i), data.find(b"\xfe", i)) if j >= 0]
    return min(found) if found else len(data)


class DatagramParser:
    """Splits one datagram into messages with `parser` (a pymavlink MAVLink made for this datagram)."""

    def __init__(self, parser):
        self.parser = parser
        self._tried: dict[int, tuple] = {}  # start -> verdict: a signed frame is checked once (replay)

    def _try(self, data: bytes, i: int):
        """-> (message or None, verdict, length): "ok", "unverified" (unknown id), "refused" (a whole
        frame the signing layer refused), "bad" (resynchronise after its first byte)."""
        if i not in self._tried:
            self._tried[i] = self._decide(data, i)
        return self._tried[i]

    def _decide(self, data: bytes, i: int):
        length = frame_length(data, i)
        if length is None or i + length > len(data):
            return None, "bad", 0
        frame = bytearray(data[i : i + length])
        if frame[0] == 0xFD and frame[2] & ~0x01:
            return None, "bad", length
        try:
            msg = self.parser.decode(frame)
        except Exception as exc:  # noqa: BLE001 - whatever pymavlink raises, the frame is garbage
            return None, ("refused" if "signature" in str(exc) else "bad"), length
        if not msg.get_type().startswith("UNKNOWN_"):
            return msg, "ok", length
        msg_id = msg.get_msgId()
        if msg_id in codec.EXTRA_CRC:
            return (msg, "ok", length) if codec.parse_extra_frame(frame) is not None else (None, "bad", length)
        return msg, "unverified", length

    def _swallows(self, data: bytes, i: int, length: int) -> bool:
        """Whether a checkable good frame starts inside the frame at i."""
        j = _next_start(data, i + 1)
        while j < i + length:
            _msg, verdict, _ = self._try(data, j)
            if verdict in ("ok", "refused"):
                return True
            j = _next_start(data, j + 1)
        return False

    def parse(self, data: bytes) -> tuple[list, int]:
        """-> (messages, garbage count) of one datagram."""
        self._tried = {}
        out, garbage, i, n = [], 0, 0, len(data)
        while i < n:
            if data[i] not in START_BYTES:
                garbage += 1  # a run of bytes that start no frame
                i = _next_start(data, i)
                continue
            msg, verdict, length = self._try(data, i)
            if verdict == "unverified" and self._swallows(data, i, length):
                verdict = "bad"
            if verdict in ("ok", "unverified"):
                out.append(msg)
                i += length
            elif verdict == "refused":
                garbage += 1
                i += length
            else:
                garbage += 1
                i = _next_start(data, i + 1)
        return out, garbage


def open_udp(url: str, source_system: int, source_component: int, rcvbuf_bytes: int = RCVBUF_BYTES) -> _Shim:
    """`udpin:HOST:PORT` or `udpout:HOST:PORT` -> an open link with a MAVLink object for sending."""
    scheme, rest = url.split(":", 1)
    host, _, port = rest.rpartition(":")
    link = UdpLink(host, int(port), listen=scheme == "udpin", rcvbuf_bytes=rcvbuf_bytes)
    link.open()
    mav = codec.mavlink.MAVLink(link, srcSystem=source_system, srcComponent=source_component)
    return _Shim(link, mav)


def datagram_parser(shim: _Shim) -> DatagramParser:
    """A parser of its own for one datagram; the signing state (key, replay timestamps) is the link's."""
    parser = codec.mavlink.MAVLink(None, srcSystem=shim.mav.srcSystem, srcComponent=shim.mav.srcComponent)
    parser.signing = shim.mav.signing
    return DatagramParser(parser)
