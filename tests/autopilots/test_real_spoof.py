"""A spoofed vehicle HEARTBEAT on a real PX4 flight (SITL, SIH quadrotor; OFFBOARD_PX4_SITL): from
another UDP socket, PX4's own system id, AUTO.LOITER, sent to the companion's port while it tracks.
The companion ignores and counts it, sends nothing to it, and flies on: PX4 stays in OFFBOARD until
the companion's own hand-back (AUTO.LOITER after "scenario done"), with no failsafe in its log."""

from __future__ import annotations

import json
import re
import time

import pytest

from tests.autopilots.autopilots import px4_sih  # noqa: F401  (module fixture)
from tests.conftest import CONFIG, wait_for
from tests.integration.test_link_faults import Injector

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
DURATION_S = 20.0


def test_a_spoofed_heartbeat_changes_nothing_on_real_px4(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "report"
    log_start = len(px4_sih.log())
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4_sih.instance),
        "--config",
        str(VEHICLE),
        "--duration",
        str(DURATION_S),
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *px4_sih.arm_flags,
    )
    assert wait_for(lambda: "at the start" in run.output() or run.popen.poll() is not None, 120), run.output()
    time.sleep(3.0)
    spoofer = Injector(px4_sih.companion_port, sysid=px4_sih.sysid)
    for _ in range(3):
        spoofer.spoof_heartbeat()
        time.sleep(0.5)
    rc = run.wait(timeout=150)
    received = spoofer.finish()
    out = run.output()
    px4_log = px4_sih.log()[log_start:]
    assert rc == 0, out + px4_log[-3000:]
    assert "left OFFBOARD" not in out
    order = [out.index(s) for s in ("vehicle in OFFBOARD", "at the start", "scenario done", "vehicle in AUTO.LOITER")]
    assert order == sorted(order), out
    link = json.loads((report / "results.json").read_text())["adaptive_mod"]["link"]
    print(
        f"real PX4, spoofed heartbeats: exit {rc}, spoofed datagrams counted {link['spoofed_datagrams']}, "
        f"the spoofer received {received}"
    )
    assert link["spoofed_datagrams"] == {spoofer.address: 3}
    assert received == 0
    assert not re.search(r"[Ff]ailsafe|RTL", px4_log), px4_log[-3000:]
