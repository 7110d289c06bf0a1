"""The flight safety rules on real autopilots: the opt-in and an error's hold, as the autopilot saw them.

PX4 (SITL, SIH quadrotor; OFFBOARD_PX4_SITL, one boot for the module): PX4's own console log is the
judge of what the vehicle was told: without --arm it never reports an arming or a take-off; after an
exception inside the control step the companion's hold (AUTO.LOITER) is confirmed by PX4's heartbeat
and the vehicle stays in the air. ArduPilot (ArduCopter SITL at 4x; OFFBOARD_ARDUPILOT_SITL): without
--arm the companion leaves once the vehicle is seen, and the vehicle's own heartbeat, read afterwards
on the same link, shows it disarmed in the mode it booted in. Each skips with the reason when unset."""

from __future__ import annotations

import json
import re
import time

import pytest

from tests.autopilots.autopilots import claim_ardupilot, px4_sih  # noqa: F401  (module fixture)
from tests.conftest import CONFIG
from tests.integration.mavclient import Client
from tests.integration.test_flight_safety import stamps

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
ARMED_OR_ENGAGED = r"[Aa]rmed by|Arming denied|Takeoff detected"  # PX4's console when told to arm/fly


def _run(px4, spawn, *args, env=None):
    return spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4.instance),
        "--config",
        str(VEHICLE),
        "--telemetry",
        "off",
        "--no-figures",
        *args,
        env=env,
    )


def test_without_arm_real_px4_is_left_alone(px4_sih, spawn):  # noqa: F811
    run = _run(px4_sih, spawn, "--duration", "10")
    rc = run.wait(timeout=90)
    out = run.output()
    assert rc == 6, out
    assert "--arm was not given" in out
    log = px4_sih.log()
    assert not re.search(ARMED_OR_ENGAGED, log), log[-2000:]


def test_an_exception_in_the_step_holds_real_px4(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "r"
    run = _run(px4_sih, spawn, "--arm", "--duration", "20", "--report", str(report), env={"OFFBOARD_TEST_RAISE": "45"})
    rc = run.wait(timeout=150)
    out = run.output()
    assert rc == 8, out + px4_sih.log()[-2000:]
    assert "InjectedFault" in out and "Traceback" in out
    (t_err,) = stamps(out, r"error: InjectedFault")
    (t_held,) = stamps(out, r"vehicle in AUTO\.LOITER")
    print(f"real PX4: error -> AUTO.LOITER shown by the vehicle {t_held - t_err:.3f} s")
    assert t_held - t_err <= 1.5  # PX4 announces a mode change on CURRENT_MODE / its 1 Hz heartbeat
    res = json.loads((report / "results.json").read_text())["adaptive_mod"]
    assert res["stop_reason"] == "internal_error" and res["steps"] == 45
    log = px4_sih.log()
    assert re.search(ARMED_OR_ENGAGED, log), log[-2000:]  # what the first test's check would have seen
    assert "Landing detected" not in log[log.find("Takeoff detected") :]


def test_without_arm_real_ardupilot_is_left_alone(spawn, tmp_path):
    sitl = claim_ardupilot(tmp_path, speedup=4.0)
    sitl.tcp = True  # its own TCP server: the companion, then the judge, connect
    try:
        sitl.start()
        for _ in range(8):  # no LOCAL_POSITION_NED before its EKF has an origin: exit 3, again
            run = spawn(
                "offboard.cli",
                "run",
                "--connect",
                sitl.companion_url,
                "--speedup",
                "4",
                "--config",
                str(CONFIG / "vehicles" / "arducopter-sitl.toml"),
                "--duration",
                "10",
                "--connect-timeout",
                "30",
                "--telemetry",
                "off",
                "--no-figures",
            )
            rc, out = run.wait(timeout=120), run.output()
            if not (rc == 3 and "telemetry did not arrive" in out):
                break
            time.sleep(2.0)
        assert rc == 6, out + sitl.log()[-2000:]
        assert "--arm was not given" in out
        judge = Client(sitl.companion_url, sysid=255, compid=190)
        try:
            hb = judge.wait_heartbeat(20)
            assert hb is not None
            assert not hb.base_mode & 128, "MAV_MODE_FLAG_SAFETY_ARMED: the vehicle was armed"
            assert hb.custom_mode == 0, f"left STABILIZE (custom mode {hb.custom_mode})"
        finally:
            judge.close()
        assert sitl.running()
    finally:
        sitl.stop()
