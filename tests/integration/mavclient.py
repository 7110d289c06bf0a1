"""A small pymavlink peer for the sitl-plant integration tests (one background thread).

The thread receives everything (timestamped with time.monotonic()) and, while
`setpoint` is set, streams it as SET_POSITION_TARGET_LOCAL_NED at `rate_hz`."""

from __future__ import annotations

import math
import os
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from offboard import ports  # noqa: E402

NAN = math.nan
MASK_VEL_YAWRATE = 1479
MASK_VEL_ONLY = 3527
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Client:
    def __init__(self, url: str, sysid: int = 1, compid: int = 191, unused: float = NAN):
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)
        self.sysid, self.compid = sysid, compid
        self.unused = unused  # unused COMMAND_LONG params: NaN as MAVSDK (PX4), 0.0 for ArduPilot
        self.vehicle_sysid: int | None = None  # from the first autopilot HEARTBEAT (PX4: instance + 1)
        self.msgs: list[tuple[float, object]] = []
        self.lock = threading.Lock()
        self.setpoint: tuple | None = None  # (frame, mask, vx, vy, vz, yaw, yaw_rate)
        self.rate_hz = 20.0
        self.last_setpoint_sent = 0.0
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_sp = time.monotonic()
        while not self._stop:
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            now = time.monotonic()
            if msg is not None:
                if (
                    self.vehicle_sysid is None
                    and msg.get_type() == "HEARTBEAT"
                    and msg.get_srcComponent() == 1
                    and msg.autopilot != 8
                ):
                    self.vehicle_sysid = msg.get_srcSystem()
                with self.lock:
                    self.msgs.append((now, msg))
            sp = self.setpoint
            if sp is not None and now >= next_sp:
                self.send_setpoint(*sp)
                self.last_setpoint_sent = time.monotonic()
                next_sp = now + 1.0 / self.rate_hz

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.conn.close()

    # ------------------------------------------------------------------ sending
    @property
    def target(self) -> tuple[int, int]:
        """The vehicle's (sysid, 1) once its heartbeat was heard, else broadcast (0, 0)."""
        return (self.vehicle_sysid, 1) if self.vehicle_sysid is not None else (0, 0)

    def send_setpoint(self, frame, mask, vx, vy, vz, yaw=0.0, yaw_rate=0.0, target=None) -> None:
        target = target or self.target
        self.conn.mav.set_position_target_local_ned_send(
            0, target[0], target[1], frame, mask, 0, 0, 0, vx, vy, vz, 0, 0, 0, yaw, yaw_rate
        )

    def command(self, cmd: int, *params: float, target=None, timeout: float = 2.0):
        """COMMAND_LONG with unused params `self.unused` (NaN as MAVSDK sends); returns the matching ACK or None."""
        target = target or self.target
        p = list(params) + [self.unused] * (7 - len(params))
        t0 = time.monotonic()
        self.conn.mav.command_long_send(target[0], target[1], cmd, 0, *p)
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout, since=t0)

    # ------------------------------------------------------------------ receiving
    def since(self, t0: float, kind: str | None = None) -> list[tuple[float, object]]:
        with self.lock:
            return [(t, m) for t, m in self.msgs if t >= t0 and (kind is None or m.get_type() == kind)]

    def wait(self, pred, timeout: float, since: float | None = None):
        t0 = time.monotonic() if since is None else since
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for _, m in self.since(t0):
                if pred(m):
                    return m
            time.sleep(0.01)
        return None

    def latest(self, kind: str):
        with self.lock:
            for _, m in reversed(self.msgs):
                if m.get_type() == kind:
                    return m
        return None

    def wait_heartbeat(self, timeout: float = 10.0):
        return self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, timeout, since=0.0)

    def announce(self, timeout: float = 10.0):
        """As a GCS does: its HEARTBEAT every 0.5 s until the vehicle's is heard (a link that learns
        its peer from the first datagram loses one sent before its socket was bound), -> that heartbeat."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            heard = self.wait_heartbeat(min(0.5, max(0.0, deadline - time.monotonic())))
            if heard is not None:
                return heard
        return None


def free_port(kind=None) -> int:
    """A currently free loopback port (UDP by default, TCP with kind='tcp')."""
    return ports.free_port(kind or "udp")


def start_plant(spawn, inst: int, *extra: str, gcs_port: int | None = None):
    """sitl-plant on PX4 instance `inst`, its GCS link aimed at a free (or given) port."""
    return spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--bind",
        "127.0.0.1",
        "--gcs-target",
        f"127.0.0.1:{gcs_port or free_port()}",
        *extra,
    )
