"""Link trust over real UDP between real processes: on a signed link a spoofer's unsigned
HEARTBEATs (a vehicle "in AUTO.LOITER", sent to the companion's port from its own socket) neither
lock the target before the vehicle is heard nor stop the flight; a second `offboard run` on the
same port, or on the same vehicle through another URL form, is refused before it commands
anything while the first flies on."""

from __future__ import annotations

import json
import os
import secrets
import socket
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from tests.conftest import CONFIG, wait_for  # noqa: E402
from tests.integration.mavclient import free_port, start_plant  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

SPEEDUP = 2.0
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)


class Spoofer:
    """Unsigned vehicle HEARTBEATs (sysid 1 / compid 1, PX4, armed, AUTO.LOITER) at 10 Hz to a port."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            hb = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                129 + 16,
                PX4_AUTO_LOITER,
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
            try:
                self.sock.sendto(hb.pack(self.enc), self.addr)
                self.sent += 1
            except OSError:
                pass

    def __enter__(self) -> Spoofer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()


def test_signed_link_ignores_spoofed_heartbeats_and_a_second_companion_is_refused(spawn, free_instance, tmp_path):
    inst = free_instance()
    key = tmp_path / "key.hex"
    key.write_text(secrets.token_hex(32) + "\n")
    companion_port = 14540 + inst
    common = (
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--signing-key",
        str(key),
        "--telemetry",
        "off",
        "--scenario",
        str(CONFIG / "scenarios" / "paper.toml"),
        "--no-figures",
        "--connect-timeout",
        "20",
    )
    env = {"OFFBOARD_LOCK_DIR": str(tmp_path / "locks")}
    with Spoofer(companion_port) as spoofer:
        # the companion starts first and hears only the spoofer: it must not take it for the vehicle
        run = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpin:127.0.0.1:{companion_port}",
            "--controller",
            "mod",
            "--duration",
            "24",
            "--report",
            str(tmp_path / "r"),
            *common,
            env=env,
        )
        assert wait_for(lambda: "ignoring unsigned HEARTBEAT" in run.output(), 20), run.output()
        assert "vehicle 1/1" not in run.output()
        plant = start_plant(spawn, inst, "--speedup", str(SPEEDUP), "--signing-key", str(key), gcs_port=free_port())
        assert wait_for(lambda: "at the start" in run.output() or run.popen.poll() is not None, 60), run.output()
        # a second companion while the first flies: same port, and the same vehicle through udpout
        second = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpin:0.0.0.0:{companion_port}",
            "--duration",
            "5",
            *common,
            env=env,
        )
        third = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpout:127.0.0.1:{14580 + inst}",
            "--duration",
            "5",
            *common,
            env=env,
        )
        assert second.wait(timeout=30) == 3 and third.wait(timeout=30) == 3
        assert run.popen.poll() is None, "the first companion flies on while the others are refused"
        for proc, resource in (
            (second, f"udp-listen-any-{companion_port}"),  # every address: overlaps the first's
            (third, f"udp-vehicle-127.0.0.1-{14580 + inst}"),
        ):
            out = proc.output()
            assert "another companion holds this link" in out and resource in out, out
            assert "vehicle 1/1" not in out and "stream" not in out  # refused before anything was sent
        rc = run.wait(timeout=60)
        out = run.output()
        assert spoofer.sent > 100
    assert rc == 0, out[-3000:] + plant.output()[-2000:]
    assert "scenario done" in out and "left OFFBOARD" not in out  # the spoofed AUTO.LOITER never counted
    link = json.loads((tmp_path / "r" / "results.json").read_text())["mod"]["link"]
    print(f"spoofed heartbeats sent {spoofer.sent}, ignored {link['ignored_unsigned_heartbeats']}; link {link}")
    # most spoofed frames are refused by the signing layer before they are parsed as a HEARTBEAT (counted
    # there as bad signatures); the session's own count holds the ones it saw and refused (a few or many)
    assert link["signed"] and link["ignored_unsigned_heartbeats"] >= 1
    plant.stop()
