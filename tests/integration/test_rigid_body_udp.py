"""`offboard run` against `sitl-plant --physics rigid-body`: two real processes over loopback UDP.

15 s of the paper's reference in calm air (--no-disturbance) at 1x, take-off and approach
included, with config/vehicles/rigid-body-prior.toml (the design-based file, which tracks this
plant better than the identified one: README, "sitl-plant physics"). Holds the tracking figure
(rmse after 10 s, i.e. over 10-15 s, still in the approach to the moving reference) within a
bound that a loaded host still meets, and that the plant's ATTITUDE on the GCS link carries the real tilt."""

from __future__ import annotations

import json
import os
import socket

import pytest

from tests.conftest import CONFIG

pytest.importorskip("rotorpy", reason="the 'sixdof' extra (rotorpy) is not installed")
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]

# nominal, calm, 1x: on a heavily loaded host the link and both loops run late and the error grows
# several times over; the bound leaves ~2x room above that
RMSE_AFTER_10S_MAX_M = 2.5


def _gcs_listener() -> tuple[socket.socket, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    return sock, sock.getsockname()[1]


def test_rigid_body_flight_over_udp(spawn, free_instance, tmp_path):
    inst = free_instance()
    gcs, gcs_port = _gcs_listener()
    plant = spawn(
        "sitl_plant.cli",
        "--physics",
        "rigid-body",
        "--instance",
        str(inst),
        "--bind",
        "127.0.0.1",
        "--gcs-target",
        f"127.0.0.1:{gcs_port}",
        "--no-disturbance",
        "--offboard-timeout",
        "3",
    )
    report = tmp_path / "flight"
    run = spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--controller",
        "nominal",
        "--config",
        str(CONFIG / "vehicles" / "rigid-body-prior.toml"),
        "--duration",
        "15",
        "--connect-timeout",
        "60",
        "--report",
        str(report),
        "--no-figures",
        "--telemetry",
        "off",
        "--stale-after",
        "1.0",
        "--heartbeat-timeout",
        "6",
    )
    mav = mavutil.mavlink.MAVLink(None)
    tilts = []
    try:
        while run.popen.poll() is None:
            try:
                data = gcs.recv(4096)
            except TimeoutError:
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "ATTITUDE":
                    tilts.append(max(abs(msg.roll), abs(msg.pitch)))
        assert run.wait(timeout=5) == 0, run.output()[-3000:]
    finally:
        gcs.close()
    plant.stop()
    result = json.loads((report / "results.json").read_text())["nominal"]
    print(f"rmse after 10 s {result['pos_rmse_after_10s_m']:.3f} m, max tilt {max(tilts):.3f} rad")
    assert result["stop_reason"] == "completed"
    assert result["pos_rmse_after_10s_m"] < RMSE_AFTER_10S_MAX_M
    # the approach accelerates hard: the vehicle tilts, never beyond 45 deg (+ overshoot)
    assert 0.1 < max(tilts) < 0.85
    assert 'state_finite": true' in plant.log_path.read_text()  # the counters printed on exit
