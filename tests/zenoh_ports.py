"""Free loopback TCP ports for zenoh endpoints in tests (never the default 7447)."""

from __future__ import annotations

import socket

_given: set[int] = set()


def free_tcp_port() -> int:
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _given and port != 7447:
            _given.add(port)
            return port
    raise RuntimeError("no free TCP port")


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"
