"""MAVLink 2 signing end to end: a signed `offboard run` flies a signed `sitl-plant` while an
unsigned injector on the same link tries to arm, switch mode, disarm and push setpoints."""

from __future__ import annotations

import json
import re
import secrets
import time

import pytest

from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import FRAME_LOCAL_NED, MASK_VEL_YAWRATE, Client, free_port, px4_mode, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

SPEEDUP = 2.0
ARM, SET_MODE = 400, 176
ARMED_FLAG = 128
OFFBOARD = px4_mode(6)


def plant_counters(output: str) -> dict:
    m = re.search(r"sitl-plant counters: (\{.*\})", output)
    assert m, output
    return json.loads(m.group(1))


def test_unsigned_injector_cannot_command_a_signed_vehicle(spawn, free_instance, tmp_path):
    inst = free_instance()
    key = tmp_path / "key.hex"
    key.write_text(secrets.token_hex(32) + "\n")
    gcs_port = free_port()
    plant = start_plant(spawn, inst, "--speedup", str(SPEEDUP), "--signing-key", str(key), gcs_port=gcs_port)
    gcs = Client(f"udpin:127.0.0.1:{gcs_port}", sysid=255, compid=190)
    injector = Client(f"udpout:127.0.0.1:{14580 + inst}", sysid=1, compid=191)
    try:
        assert gcs.wait_heartbeat(20) is not None, plant.output()
        # on the ground: no ACK to anything unsigned, and the vehicle stays disarmed
        assert injector.command(ARM, 1, 21196, timeout=1.0) is None
        assert injector.command(SET_MODE, 1, 6, timeout=1.0) is None
        injector.setpoint = (FRAME_LOCAL_NED, MASK_VEL_YAWRATE, 3.0, 0.0, -2.0, 0.0, 0.0)
        time.sleep(1.0)
        hb = gcs.latest("HEARTBEAT")
        assert not hb.base_mode & ARMED_FLAG and hb.custom_mode != OFFBOARD

        # the signed controller flies while the injector keeps trying
        run = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpin:127.0.0.1:{14540 + inst}",
            "--speedup",
            str(SPEEDUP),
            "--solver",
            "rti",
            "--signing-key",
            str(key),
            "--controller",
            "adaptive_mod",
            "--duration",
            "8",
            "--scenario",
            str(CONFIG / "scenarios" / "paper.toml"),
            "--telemetry",
            "off",
            "--report",
            str(tmp_path / "r"),
            "--no-figures",
            "--connect-timeout",
            "20",
        )
        assert wait_for(lambda: "at the start" in run.output() or run.popen.poll() is not None, 60), run.output()
        t_track = time.monotonic()
        while run.popen.poll() is None and time.monotonic() - t_track < 30:
            injector.command(SET_MODE, 1, 4, 6, timeout=0.2)  # AUTO.LAND
            injector.command(ARM, 0, 21196, timeout=0.2)  # forced disarm
        rc = run.wait(timeout=30)
        out = run.output()
        assert rc == 0, out + plant.output()
        assert "scenario done" in out
        # during tracking the vehicle stayed armed in OFFBOARD (the injector never switched it)
        tracking = [m for t, m in gcs.since(t_track + 0.5, "HEARTBEAT") if t < t_track + 3.5]
        assert tracking and all(m.base_mode & ARMED_FLAG and m.custom_mode == OFFBOARD for m in tracking)
        results = json.loads((tmp_path / "r" / "results.json").read_text())
        assert results["adaptive_mod"]["stop_reason"] == "completed"
        # the injector's setpoints (3 m/s north) never moved it: the controller's tracking error stays small
        assert results["adaptive_mod"]["pos_rmse_m"] < 3.0
        # the plant counted what it refused
        injector.setpoint = None
        plant.stop()
        counters = plant_counters(plant.log_path.read_text())
        assert counters["faults"]["bad_signature"] > 50, counters
        assert counters["signing"]["onboard"]["reject_count"] > 50
    finally:
        injector.close()
        gcs.close()
