"""`offboard run` on a real ArduPilot (ArduCopter SITL, its "quad" physics, default parameters), end to end.

Needs OFFBOARD_ARDUPILOT_SITL (the arducopter-sitl folder; skipped with the reason otherwise).
Nothing set on the autopilot (its stream rates are 0 until the
companion asks, unused COMMAND_LONG fields must not be NaN, EKF/GPS settle before it may arm: the
product deals with all three). The GUIDED flow: arm, NAV_TAKEOFF, velocity setpoints, hand-back held
in GUIDED. Paper reference, 20 s, the default controller (adaptive_mod), the identified vehicle file.
Real time: about 70-90 s (~30 s of them the EKF settling).

Tolerance: 0.035 m after 10 s (with the file's velocity bias estimate and adaptive Lambda 0.5;
docs/autopilots.md section 4), about 2.5x what these flights track to.
"""

from __future__ import annotations

import time

import pytest

from offboard.config import load_config
from tests.autopilots.autopilots import arducopter, check_flight  # noqa: F401  (fixture)
from tests.conftest import CONFIG

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "arducopter-sitl.toml"
DURATION_S = 20.0


def _fly(arducopter, spawn, report):  # noqa: F811
    run = spawn(
        "offboard.cli",
        "run",
        "--connect",
        arducopter.companion_url,
        "--config",
        str(VEHICLE),
        "--duration",
        str(DURATION_S),
        "--connect-timeout",
        "30",
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *arducopter.arm_flags,
    )
    return run.wait(timeout=180), run.output()


def test_adaptive_mod_flies_the_paper_reference_on_real_ardupilot(arducopter, spawn, tmp_path):  # noqa: F811
    # SITL's own default link, a TCP server (what MAVProxy connects to): the companion may come and go.
    # Until its EKF has an origin (GPS, ~20-40 s after boot) ArduPilot sends no LOCAL_POSITION_NED at
    # all, which `offboard run` reports as "telemetry did not arrive" (exit 3): then it is started again.
    arducopter.tcp = True
    arducopter.start()
    report = tmp_path / "report"
    for attempt in range(8):  # noqa: B007 (printed after the loop)
        rc, out = _fly(arducopter, spawn, report)
        if not (rc == 3 and "telemetry did not arrive: LOCAL_POSITION_NED" in out):
            break
        time.sleep(5.0)
    print(f"flown on attempt {attempt + 1}")
    assert rc == 0, out + arducopter.log()[-3000:]
    assert arducopter.running(), "the autopilot process must survive the flight (no floating-point trap)"
    order = [
        out.index(s)
        for s in (
            "ardupilot",
            "vehicle in GUIDED",
            "] armed",
            "takeoff to",
            "at the start",
            "scenario done",
            "holding in GUIDED at zero velocity",
        )
    ]
    assert order == sorted(order), out
    r = check_flight(
        report, "adaptive_mod", DURATION_S, 0.035, "real ArduPilot", load_config(VEHICLE).controller.mu_max
    )
    # GUID_TIMEOUT lowered to the vehicle file's 1 s for the flight, Copter's 3 s back after it (the
    # vehicle's PARAM_VALUE echoes; tests/autopilots/test_real_guided_timeout.py reads it independently)
    assert "GUID_TIMEOUT 3 s -> 1 s" in out and "GUID_TIMEOUT restored to 3 s" in out, out
    assert r["link"]["guided_timeout"]["set_s"] == 1.0 and r["link"]["guided_timeout"]["restored_s"] == 3.0
