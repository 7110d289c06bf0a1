"""Loopback port look-ups for the tools that start processes (bench fleet, benchmarks, tests).

PX4 SITL conventions: instance I uses UDP 14540+I (companion), 14580+I (vehicle offboard
link) and 18570+I (vehicle GCS link). sitl_plant has no need of these (it binds what it is told).
"""

from __future__ import annotations

import socket

PX4_PORT_BASES = (14540, 14580, 18570)
_KINDS = {"udp": socket.SOCK_DGRAM, "tcp": socket.SOCK_STREAM}


def port_free(port: int, kind: str = "udp") -> bool:
    """Whether a new socket of `kind` could take 127.0.0.1:`port` now.

    TCP: the test bind sets SO_REUSEADDR, as every TCP listener does (Zenoh's included), so a port
    whose only sockets are connections in TIME-WAIT (their owner exited a moment ago) counts as
    free: a listener can bind it, and one that is LISTENING still makes the bind fail. UDP: a plain
    bind (SO_REUSEADDR would let it share a port another socket holds)."""
    with socket.socket(socket.AF_INET, _KINDS[kind]) as s:
        if kind == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(kind: str = "udp") -> int:
    """A loopback port free right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, _KINDS[kind]) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def instance_ports(inst: int) -> tuple[int, ...]:
    return tuple(base + inst for base in PX4_PORT_BASES)


def free_instances(count: int, start: int = 400, stop: int = 1000) -> list[int]:
    """`count` PX4 instance numbers in [start, stop) whose three UDP ports are free now."""
    found = []
    for inst in range(start, stop):
        if all(port_free(p) for p in instance_ports(inst)):
            found.append(inst)
            if len(found) == count:
                return found
    raise RuntimeError(f"only {len(found)} free PX4 instances for {count}")
