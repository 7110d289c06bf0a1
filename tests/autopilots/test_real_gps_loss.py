"""GPS loss on real PX4 SIH (OFFBOARD_PX4_SITL): mid-flight, PX4's simulated GPS is told it sees no
satellites (SIM_GPS_USED 0: its GPS then reports fix 0, the EKF dead-reckons). The companion must
stop within 0.5 s of PX4's GPS_RAW_INT saying so, after asking for AUTO.LOITER, and say why; what
PX4 does afterwards (its estimator flags, its own failsafe) is watched on the same link and printed."""

from __future__ import annotations

import json
import re
import time

import pytest

from tests.autopilots.autopilots import px4_sih  # noqa: F401  (module fixture)
from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import Client
from tests.integration.test_flight_safety import stamps

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
PX4_MODES = {(4, 3): "AUTO.LOITER", (4, 6): "AUTO.LAND", (4, 5): "AUTO.RTL", (6, 0): "OFFBOARD", (2, 0): "ALTCTL"}


def _mode(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub), PX4_MODES.get((main, 0), f"main {main} sub {sub}"))


def test_real_px4_gps_loss_stops_within_half_a_second(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "r"
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4_sih.instance),
        "--config",
        str(VEHICLE),
        "--telemetry",
        "off",
        "--no-figures",
        "--arm",
        "--controller",
        "nominal",
        "--duration",
        "30",
        "--report",
        str(report),
    )
    try:
        assert wait_for(lambda: "flying the scenario" in run.output(), 120), run.output()[-3000:]
        time.sleep(3.0)
        px4_sih.param_set("SIM_GPS_USED", 0)
        injected = time.monotonic()
        assert wait_for(lambda: "stopping: navigation" in run.output(), 10), run.output()[-3000:]
        seen = time.monotonic()
        rc = run.wait(timeout=30)
        out = run.output()
        assert rc == 9, out[-3000:]
        line = re.search(r"stopping: navigation: PX4 reports GPS fix 0 .*\(([\d.]+) s after the report\)", out)
        assert line, out[-3000:]
        (t_stop,) = stamps(out, r"stopping: navigation")
        held = stamps(out, r"vehicle in AUTO\.LOITER")
        # after our exit, what PX4 does by itself: its mode, landed state and estimator flags
        judge = Client(px4_sih.companion_url, sysid=255, compid=190)
        try:
            judge.announce()
            for msg_id in (230, 24, 245):
                judge.conn.mav.command_long_send(px4_sih.sysid, 1, 511, 0, msg_id, 2e5, 0, 0, 0, 0, 0)
            t0 = time.monotonic()
            time.sleep(15.0)
            seen_modes, flags, landed = [], [], []
            for t, m in judge.since(t0):
                kind = m.get_type()
                if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                    name = _mode(m.custom_mode)
                    if not seen_modes or seen_modes[-1][1] != name:
                        seen_modes.append((round(t - injected, 1), name))
                elif kind == "ESTIMATOR_STATUS" and (not flags or flags[-1][1] != m.flags):
                    flags.append((round(t - injected, 1), m.flags, round(m.pos_horiz_accuracy, 1)))
                elif kind == "EXTENDED_SYS_STATE" and (not landed or landed[-1][1] != m.landed_state):
                    landed.append((round(t - injected, 1), m.landed_state))
        finally:
            judge.close()
        print(
            f"real PX4 GPS loss: our stop {float(line.group(1)):.3f} s after PX4's GPS_RAW_INT fix 0 arrived, "
            f"{seen - injected:.2f} s after SIM_GPS_USED 0 was set (polled); AUTO.LOITER shown "
            f"{(held[0] - t_stop) if held else float('nan'):.2f} s after the stop. Afterwards (s after the "
            f"injection): modes {seen_modes}, ESTIMATOR_STATUS (flags, accuracy m) {flags}, landed_state {landed}"
        )
        assert float(line.group(1)) <= 0.5
        assert "requesting AUTO.LOITER" in out[out.find("stopping: navigation") :]
        res = json.loads((report / "results.json").read_text())["nominal"]
        assert res["stop_reason"] == "navigation_lost"
    finally:
        px4_sih.param_set("SIM_GPS_USED", 10)
