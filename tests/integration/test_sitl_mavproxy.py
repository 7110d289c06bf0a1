"""MAVProxy 1.8.75 (headless, commands on stdin) sees sitl-plant's modes and arming on the GCS link."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import wait_for
from tests.integration.mavclient import Client, free_port, px4_mode, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _mavproxy() -> str:
    exe = Path(sys.executable).parent / "mavproxy.py"
    found = str(exe) if exe.exists() else shutil.which("mavproxy.py")
    if not found:
        pytest.skip("MAVProxy not installed (pip install -e .[test])")
    return found


class MavProxy:
    def __init__(self, master: str, workdir: Path):
        self.log = workdir / "mavproxy.out"
        self._out = self.log.open("wb")
        # cwd and --state-basedir in tmp: MAVProxy writes mav.tlog and state there
        self.proc = subprocess.Popen(
            [sys.executable, _mavproxy(), "--master", master, "--state-basedir", str(workdir)],
            cwd=workdir,
            stdin=subprocess.PIPE,
            stdout=self._out,
            stderr=subprocess.STDOUT,
        )

    def text(self) -> str:
        self._out.flush()
        return self.log.read_text(errors="replace")

    def send(self, line: str) -> None:
        self.mark = len(self.text())
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    mark = 0

    def expect(self, needle: str, timeout: float) -> bool:
        """needle appears in the output printed since the last command sent."""
        return bool(wait_for(lambda: needle in self.text()[self.mark :], timeout, 0.1))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._out.close()


def test_mavproxy_sees_mode_changes_and_arming(spawn, free_instance, tmp_path):
    inst = free_instance()
    gcs_port = free_port()
    observer = Client(f"udpin:127.0.0.1:{14540 + inst}")  # independent witness on the offboard link
    mp = MavProxy(f"udpin:127.0.0.1:{gcs_port}", tmp_path)
    try:
        start_plant(spawn, inst, "--no-disturbance", "--speedup", "2", gcs_port=gcs_port)
        assert mp.expect("Detected vehicle", 20) or mp.expect("online system 1", 1), mp.text()
        mp.send("long DO_SET_MODE 1 3 0")  # PX4: `mode NAME` crashes MAVProxy, this works
        assert mp.expect("Mode POSCTL", 10), mp.text()
        assert observer.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == px4_mode(3), 5)
        mp.send("arm throttle")
        assert mp.expect("ARMED", 10), mp.text()
        assert observer.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128, 5)
        mp.send("long DO_SET_MODE 1 4 2")  # AUTO.TAKEOFF -> climbs, then AUTO.LOITER
        assert mp.expect("TAKEOFF>", 10), mp.text()  # its prompt shows the mode it saw
        assert mp.expect("Mode LOITER", 20), mp.text()
        assert -observer.latest("LOCAL_POSITION_NED").z > 2.0
        mp.send("long DO_SET_MODE 1 4 6")  # AUTO.LAND -> lands and disarms
        assert mp.expect("Mode LAND", 10), mp.text()
        assert mp.expect("DISARMED", 30), mp.text()
        t = time.monotonic()
        assert observer.wait(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & 128, 5, since=t)
    finally:
        mp.close()
        observer.close()


def test_mavproxy_flies_the_ardupilot_persona_over_tcp(spawn, free_instance, tmp_path):
    inst = free_instance()
    tcp = free_port("tcp")
    observer = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=255, compid=191, unused=0.0)
    start_plant(spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp), "--no-disturbance", "--speedup", "2")
    assert observer.wait_heartbeat(10) is not None
    # ArduPilot streams nothing on a link until asked (MAVProxy asks on its own TCP link only)
    assert observer.command(511, 32, 100000).result == 0
    mp = MavProxy(f"tcp:127.0.0.1:{tcp}", tmp_path)
    try:
        assert mp.expect("Mode STABILIZE", 20), mp.text()
        mp.send("mode GUIDED")  # ArduPilot: MAVProxy's own mode names work
        assert mp.expect("Mode GUIDED", 10), mp.text()
        mp.send("arm throttle")
        assert mp.expect("ARMED", 10), mp.text()
        mp.send("takeoff 3")
        assert mp.expect("NAV_TAKEOFF: ACCEPTED", 10), mp.text()
        assert wait_for(lambda: -observer.latest("LOCAL_POSITION_NED").z > 2.9, 10)
        p0 = observer.latest("LOCAL_POSITION_NED")
        mp.send("velocity 1 0 0")  # one SET_POSITION_TARGET_LOCAL_NED, BODY_NED forward
        # the vehicle faces east (spawn yaw 0 ENU = 90 deg NED): body-forward is east
        assert wait_for(lambda: observer.latest("LOCAL_POSITION_NED").y > p0.y + 1.0, 5)
        assert abs(observer.latest("LOCAL_POSITION_NED").x - p0.x) < 0.1
        assert mp.expect("setpoint timeout", 10), mp.text()  # GUID_TIMEOUT: a single target is not a stream
        mp.send("mode LAND")
        assert mp.expect("DISARMED", 30), mp.text()
        assert observer.latest("HEARTBEAT").custom_mode == 9 and not observer.latest("HEARTBEAT").base_mode & 128
    finally:
        mp.close()
        observer.close()
