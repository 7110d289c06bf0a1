"""Round trip over MAVLink: `sitl-plant` simulates a vehicle whose xi differs from the file
by seeded factors in [0.7, 1.3]; `offboard run` flies the excitation scenario and writes its
--report CSV; `offboard identify` recovers every identifiable parameter within 3 % (README: 1.5 %).

Two processes over loopback UDP at --speedup 2, 40 s of scenario (~25 s wall). The log is
what the companion saw: measured velocities and the commands it sent, with the link's
latency (reported as dead time) and the loop's timing jitter (resampled)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from tests.conftest import CONFIG
from tests.integration.test_run import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = "2"
SEED = 3


def test_identify_round_trip_over_udp(spawn, free_instance, tmp_path):
    inst = free_instance()
    scen = tmp_path / "identify_seeded.toml"
    scen.write_text((CONFIG / "scenarios" / "identify.toml").read_text() + f"\n[plant]\nxi_scale_seed = {SEED}\n")
    truth = np.array(load_scenario(scen).plant.apply(load_config(CONFIG / "m100.toml").vehicle.xi))
    plant = spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--speedup",
        SPEEDUP,
        "--scenario",
        str(scen),
        "--no-disturbance",
        "--gcs-target",
        f"127.0.0.1:{free_port()}",
    )
    report = tmp_path / "flight"
    run = spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--speedup",
        SPEEDUP,
        "--solver",
        "rti",
        "--controller",
        "nominal",
        "--scenario",
        str(CONFIG / "scenarios" / "identify.toml"),
        "--duration",
        "40",
        "--connect-timeout",
        "20",
        "--report",
        str(report),
        "--no-figures",
    )
    assert run.wait(timeout=120) == 0, run.output()[-3000:]
    plant.stop()
    ident = spawn("offboard.cli", "identify", str(report / "nominal.csv"), "--out", str(tmp_path / "mine.toml"))
    assert ident.wait(timeout=120) == 0, ident.output()[-3000:]
    print(ident.output())
    fit = json.loads((tmp_path / "mine.fit.json").read_text())
    assert fit["not_identifiable"] == ["xi2", "xi4", "xi6", "xi7", "xi8", "xi12", "xi15", "xi17", "xi18"]
    got = np.array(load_config(tmp_path / "mine.toml").vehicle.xi)
    ok = np.array([p["identifiable"] for p in fit["parameters"]])
    rel = np.abs(got[ok] / truth[ok] - 1)
    print(f"identified over UDP: worst relative error {100 * rel.max():.2f} %")
    # README: within 1.5 % over MAVLink; 2x that
    np.testing.assert_allclose(got[ok], truth[ok], rtol=0.03)
    # the link and the plant's 300 Hz loop delay the command a little; far below a control period x 3
    assert max(a["dead_time_s"] for a in fit["axes"]) < 0.1
