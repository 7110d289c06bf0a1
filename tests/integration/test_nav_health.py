"""Navigation health against sitl-plant (real processes, loopback UDP): the plant's `--gps-loss-at`
makes GPS_RAW_INT say fix 0 mid-flight while its estimate dead-reckons; `offboard run` must ask for
a hold and stop (exit 9) within 0.5 s of the plant's flag, and say why. A healthy flight is not
touched by the check."""

from __future__ import annotations

import json
import re

import pytest

from tests.integration.faultkit import SPEEDUP, read_truth, start_plant, start_run
from tests.integration.mavclient import free_port

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

LOSS_AFTER_LIFTOFF_S = 12.0  # the approach to the paper's start takes ~8 s: this is mid-track


def _fly(spawn, free_instance, tmp_path, *plant_args, duration=20.0):
    inst = free_instance()
    plant, truth = start_plant(spawn, inst, tmp_path, *plant_args)
    report = tmp_path / "r"
    run = start_run(spawn, f"udpin:127.0.0.1:{14540 + inst}", report, "--telemetry", "off", duration=duration)
    rc = run.wait(timeout=150)
    plant.stop()
    return rc, run.output(), plant.log_path.read_text(errors="replace"), read_truth(truth), report


def test_gps_loss_mid_flight_stops_with_a_hold(spawn, free_instance, tmp_path):
    rc, out, plant_out, rows, report = _fly(spawn, free_instance, tmp_path, "--gps-loss-at", str(LOSS_AFTER_LIFTOFF_S))
    assert rc == 9, out + plant_out[-2000:]
    m = re.search(r"sitl-plant gps: lost at t=([\d.]+) s", plant_out)
    assert m, plant_out[-2000:]
    t_loss = float(m.group(1))
    line = re.search(r"stopping: navigation: PX4 reports GPS fix 0 .*\(([\d.]+) s after the report\); stopping", out)
    assert line, out[-3000:]
    assert "requesting AUTO.LOITER" in out[line.end() :]
    # the plant's truth log: when its vehicle switched to the hold we asked for (simulated seconds)
    held = [float(r["t_s"]) for r in rows if float(r["t_s"]) >= t_loss and r["mode"] == "AUTO.LOITER"]
    assert held, sorted({r["mode"] for r in rows})
    before = [r["mode"] for r in rows if float(r["t_s"]) < t_loss]
    assert before[-1] == "OFFBOARD"  # still ours when the GPS went
    latency_s = held[0] - t_loss
    seen_s = float(line.group(1))
    print(
        f"gps loss at t={t_loss:.3f} s (sim): our stop {seen_s:.3f} s after the report arrived, AUTO.LOITER in "
        f"the plant {latency_s:.3f} s (simulated, speedup {SPEEDUP:g}) after its flag"
    )
    assert latency_s <= 0.5
    res = json.loads((report / "results.json").read_text())["adaptive_mod"]
    assert res["stop_reason"] == "navigation_lost"
    assert "GPS fix 0" in res["navigation"]["lost"]["why"]


def test_healthy_flight_is_unaffected_by_the_navigation_check(spawn, free_instance, tmp_path):
    rc, out, plant_out, _, report = _fly(spawn, free_instance, tmp_path, duration=12.0)
    assert rc == 0, out + plant_out[-2000:]
    assert "navigation" not in out and "health unknown" not in out
    res = json.loads((report / "results.json").read_text())["adaptive_mod"]
    assert res["navigation"]["lost"] is None and "valid" in res["navigation"]["last"]


def test_gps_loss_on_the_ardupilot_persona_stops_in_guided(spawn, free_instance, tmp_path):
    """The ArduPilot persona sends EKF_STATUS_REPORT and GPS_RAW_INT only when asked (as Copter):
    the companion asks, sees the fix go, and stops; its hold is GUIDED at zero velocity, where it is."""
    inst = free_instance()
    tcp = free_port("tcp")
    plant, truth = start_plant(
        spawn, inst, tmp_path, "--autopilot", "ardupilot", "--tcp-port", str(tcp), "--gps-loss-at", "14"
    )
    report = tmp_path / "r"
    run = start_run(spawn, f"tcp:127.0.0.1:{tcp}", report, "--telemetry", "off", duration=20.0)
    rc = run.wait(timeout=150)
    plant.stop()
    out, plant_out = run.output(), plant.log_path.read_text(errors="replace")
    assert rc == 9, out + plant_out[-2000:]
    line = re.search(r"stopping: navigation: ArduPilot reports GPS fix 0 .*\(([\d.]+) s after the report\)", out)
    assert line, out[-3000:]
    assert "holding in GUIDED at zero velocity" in out[line.end() :]
    assert float(line.group(1)) <= 0.5
    rows = read_truth(truth)
    assert rows[-1]["mode"] == "GUIDED" and rows[-1]["armed"] == "1"
    print(f"ArduPilot persona: stopped {float(line.group(1)):.3f} s after the fix-0 report arrived")
