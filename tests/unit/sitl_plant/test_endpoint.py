"""The plant's links over loopback sockets, in-process (no plant process)."""

import select
import socket
import time

from sitl_plant.endpoint import TcpServerLink, UdpLink, make_parser, mavlink


def _hb():
    return mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)


def _recv_udp(sock, timeout=1.0):
    sock.settimeout(timeout)
    data, _ = sock.recvfrom(65535)
    return make_parser().parse_buffer(data)


def test_udp_default_target_then_whoever_spoke():
    first = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    first.bind(("127.0.0.1", 0))
    link = UdpLink("t", ("127.0.0.1", 0), first.getsockname()).open()
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link.send(_hb())
        assert _recv_udp(first)[0].get_type() == "HEARTBEAT"  # default target
        other.sendto(b"\x00garbage", link.sock.getsockname())
        select.select([link.sock], [], [], 1.0)
        got = link.receive([link.sock])
        assert got and got[0].msg.get_type() == "BAD_DATA"
        link.send(_hb())
        assert _recv_udp(first)[0].get_type() == "HEARTBEAT"  # garbage does not take the stream
        mav = make_parser(9, 191)
        mav.send(_hb())
        other.sendto(mav.file.data, link.sock.getsockname())
        select.select([link.sock], [], [], 1.0)
        assert link.receive([link.sock])[0].msg.get_type() == "HEARTBEAT"
        link.send(_hb())
        assert _recv_udp(other)[0].get_type() == "HEARTBEAT"  # now the peer that spoke
    finally:
        link.close()
        first.close()
        other.close()


def test_tcp_messages_stay_whole_and_a_stalled_client_is_dropped():
    link = TcpServerLink("tcp", ("127.0.0.1", 0)).open()
    port = link.server.getsockname()[1]
    reader = socket.create_connection(("127.0.0.1", port))
    staller = socket.create_connection(("127.0.0.1", port))
    staller.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        deadline = time.monotonic() + 2
        while len(link.clients) < 2 and time.monotonic() < deadline:
            ready, _, _ = select.select(link.fileno_list(), [], [], 0.1)
            link.receive(ready)
        assert len(link.clients) == 2
        for conn in link.clients:  # small kernel buffers: the backlog builds up in the link
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        parser = make_parser()
        received = []
        big = mavlink.MAVLink_statustext_message(6, b"x" * 50)
        for i in range(20000):  # ~1.3 MB: more than the staller's buffers + MAX_PENDING
            link.send(big)
            if i % 200 == 0:
                reader.setblocking(False)
                try:
                    while True:
                        chunk = reader.recv(1 << 16)
                        if not chunk:
                            break
                        received.extend(parser.parse_buffer(chunk) or [])
                except BlockingIOError:
                    pass
        assert len(link.clients) == 1  # the staller was let go
        assert received and all(m.get_type() == "STATUSTEXT" for m in received)  # no torn frames
    finally:
        link.close()
        reader.close()
        staller.close()
