"""A companion SIGKILLed mid-flight on real ArduCopter SITL: the vehicle stops after GUID_TIMEOUT,
lowered from Copter's 3 s to the vehicle file's 1 s; and the next normal run puts the user's 3 s back.

The independent listener is a UDP relay in the test process between SITL (its SERIAL0 sends to the
relay) and the companion: it survives the kill, keeps hearing the autopilot's LOCAL_POSITION_NED
(the stream the companion asked for goes on) and asks the autopilot for GUID_TIMEOUT itself
(PARAM_REQUEST_READ as a GCS, sysid 255). Needs OFFBOARD_ARDUPILOT_SITL; real time, ~3 min a case."""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time

import pytest

from tests.autopilots.autopilots import arducopter  # noqa: F401  (fixture)
from tests.conftest import CONFIG, wait_for

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.faults]

VEHICLE = CONFIG / "vehicles" / "arducopter-sitl.toml"


class Relay:
    """SITL <-> companion, forwarding every datagram; records the vehicle's velocity and params."""

    def __init__(self, sitl_port: int):
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", sitl_port))  # before SITL starts: it gives up on refusals
        self.companion_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.companion_side.bind(("127.0.0.1", 0))
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        self.companion_port = probe.getsockname()[1]
        probe.close()
        self.sitl_addr = None
        self.velocity: list[tuple[float, float]] = []  # (monotonic, horizontal speed)
        self.params: list[tuple[float, str, float]] = []
        self._mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self._mav.robust_parsing = True
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import select

        while not self._stop:
            ready, _, _ = select.select([self.vehicle_side, self.companion_side], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.vehicle_side:
                    self.sitl_addr = addr
                    self.companion_side.sendto(data, ("127.0.0.1", self.companion_port))
                    self._note(data)
                elif self.sitl_addr is not None:
                    self.vehicle_side.sendto(data, self.sitl_addr)

    def _note(self, data: bytes) -> None:
        now = time.monotonic()
        for msg in self._mav.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                self.velocity.append((now, math.hypot(msg.vx, msg.vy)))
            elif kind == "PARAM_VALUE":
                self.params.append((now, msg.param_id, float(msg.param_value)))

    def param(self, name: str) -> float | None:
        for _ in range(3):
            t0 = time.monotonic()
            msg = self._mav.param_request_read_encode(1, 1, name.encode(), -1)
            self.vehicle_side.sendto(msg.pack(self._mav), self.sitl_addr)
            got = wait_for(lambda t0=t0: [v for t, n, v in self.params if t >= t0 and n == name], 2.0)
            if got:
                return got[-1]
        return None

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.vehicle_side.close()
        self.companion_side.close()


def _run(spawn, relay, vehicle, duration: str, *extra: str):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--connect",
        f"udpin:127.0.0.1:{relay.companion_port}",
        "--config",
        str(vehicle),
        "--duration",
        duration,
        "--connect-timeout",
        "30",
        "--telemetry",
        "off",
        *extra,
    )


def _fly_until_tracking(spawn, relay, vehicle, tmp_path):
    """Start `offboard run` until it is tracking (ArduPilot sends no position before its EKF origin)."""
    for _ in range(8):
        run = _run(spawn, relay, vehicle, "60", "--report", str(tmp_path / "killed"), "--no-figures")
        wait_for(lambda r=run: "at the start" in r.output() or r.popen.poll() is not None, 150, interval=0.1)
        if run.popen.poll() is None:
            return run
        assert "telemetry did not arrive: LOCAL_POSITION_NED" in run.output(), run.output()[-3000:]
        time.sleep(5.0)
    raise AssertionError("ArduPilot never streamed its position")


def _stop_times(relay, t_kill: float) -> tuple[float, float, float]:
    """(speed at the kill, s until the speed fell below half of it, s until below 0.2 m/s)."""
    at_kill = [v for t, v in relay.velocity if t <= t_kill][-1]
    after = [(t - t_kill, v) for t, v in relay.velocity if t > t_kill]
    half = next(dt for dt, v in after if v < 0.5 * at_kill)
    still = next(dt for dt, v in after if v < 0.2)
    return at_kill, half, still


BASELINE = pytest.mark.skipif(
    not os.environ.get("OFFBOARD_BASELINES"),
    reason="Copter's default 3 s, the figure the lowered timeout is compared with: set OFFBOARD_BASELINES=1",
)


@pytest.mark.parametrize(
    "guided_timeout_s",
    [pytest.param(1.0, id="vehicle-file-1s"), pytest.param(None, id="copter-default-3s", marks=BASELINE)],
)
def test_killed_companion_real_ardupilot_stops_after_guid_timeout(
    arducopter,  # noqa: F811
    spawn,
    tmp_path,
    monkeypatch,
    guided_timeout_s,
):
    monkeypatch.setenv("OFFBOARD_LOCK_DIR", str(tmp_path / "locks"))  # the state file with the original
    vehicle = VEHICLE
    if guided_timeout_s is None:
        vehicle = tmp_path / "no-guided-timeout.toml"
        vehicle.write_text(VEHICLE.read_text().replace("guided_timeout_s = 1.0", ""))
    relay = Relay(arducopter.port)
    try:
        arducopter.start()
        run = _fly_until_tracking(spawn, relay, vehicle, tmp_path)
        if guided_timeout_s is not None:
            assert "GUID_TIMEOUT 3 s -> 1 s" in run.output(), run.output()[-3000:]
        time.sleep(5.0)  # tracking the paper reference: moving
        t_kill = time.monotonic()
        run.popen.send_signal(signal.SIGKILL)
        run.popen.wait(timeout=10)
        time.sleep(6.0)
        at_kill, half_s, still_s = _stop_times(relay, t_kill)
        expected = guided_timeout_s or 3.0
        print(
            f"real ArduCopter, GUID_TIMEOUT {expected:g} s: {at_kill:.2f} m/s at SIGKILL; below half of it "
            f"{half_s:.2f} s after, below 0.2 m/s {still_s:.2f} s after"
        )
        assert at_kill > 0.3  # it was moving
        # flies the last setpoint for GUID_TIMEOUT, then brakes (2.5 m/s^2, jerk-limited)
        assert expected - 0.3 <= half_s <= expected + 1.0, half_s
        assert relay.param("GUID_TIMEOUT") == pytest.approx(expected)  # a kill cannot restore it
        if guided_timeout_s is None:
            return
        # the next normal run restores Copter's 3 s from the state file, not the 1 s it finds
        again = _run(spawn, relay, vehicle, "3", "--takeover", "--max-start-distance", "100")
        assert again.wait(timeout=120) == 0, again.output()[-3000:]
        out = again.output()
        assert "left lowered by a companion that did not finish" in out and "GUID_TIMEOUT restored to 3 s" in out, out
        assert relay.param("GUID_TIMEOUT") == pytest.approx(3.0)
    finally:
        relay.close()
