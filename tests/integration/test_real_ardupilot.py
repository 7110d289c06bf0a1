"""`offboard run` on a real ArduPilot (ArduCopter SITL, its "quad" physics, default parameters), end to end.

Needs OFFBOARD_ARDUPILOT_SITL (the arducopter-sitl folder; skipped with the reason otherwise). Nothing set on the autopilot (its stream rates are 0 until the
companion asks, unused COMMAND_LONG fields must not be NaN, EKF/GPS settle before it may arm: the
product deals with all three). The GUIDED flow: arm, NAV_TAKEOFF, velocity setpoints, hand-back held
in GUIDED. Paper reference, 25 s, the default controller (adaptive_mod), the identified vehicle file.
Real time: about 70-90 s (~30 s of them the EKF settling).

Tolerances: measured 0.27-0.31 m after 10 s on 60 s flights (docs/autopilots.md); ~2x that here.
"""

from __future__ import annotations

import json
import time

import pytest

from tests.conftest import CONFIG
from tests.integration.autopilots import arducopter  # noqa: F401  (fixture)

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "arducopter-sitl.toml"
DURATION_S = 25.0


def _fly(arducopter, spawn, report):  # noqa: F811
    run = spawn("offboard.cli", "run", "--connect", arducopter.companion_url, "--config", str(VEHICLE),
                "--duration", str(DURATION_S), "--connect-timeout", "30", "--telemetry", "off", "--no-figures",
                "--report", str(report), *arducopter.arm_flags)
    return run.wait(timeout=180), run.output()


def test_adaptive_mod_flies_the_paper_reference_on_real_ardupilot(arducopter, spawn, tmp_path):  # noqa: F811
    # SITL's own default link, a TCP server (what MAVProxy connects to): the companion may come and go.
    # Until its EKF has an origin (GPS, ~20-40 s after boot) ArduPilot sends no LOCAL_POSITION_NED at
    # all, which `offboard run` reports as "telemetry did not arrive" (exit 3): then it is started again.
    arducopter.tcp = True
    arducopter.start()
    report = tmp_path / "report"
    for attempt in range(8):
        rc, out = _fly(arducopter, spawn, report)
        if not (rc == 3 and "telemetry did not arrive: LOCAL_POSITION_NED" in out):
            break
        time.sleep(5.0)
    print(f"flown on attempt {attempt + 1}")
    assert rc == 0, out + arducopter.log()[-3000:]
    assert arducopter.running(), "the autopilot process must survive the flight (no floating-point trap)"
    order = [out.index(s) for s in ("ardupilot", "vehicle in GUIDED", "] armed", "takeoff to", "at the start",
                                    "scenario done")]
    assert order == sorted(order), out
    data = json.loads((report / "results.json").read_text())
    r = data["adaptive_mod"]
    print(f"real ArduPilot: rmse after 10 s {r['pos_rmse_after_10s_m']:.3f} m, at bound "
          f"{r['chatter']['at_bound_fraction']}, loop p99 {r['loop_ms']['p99']:.1f} ms, guard {r['guard']}")
    # the whole scenario was flown (on a loaded host deadline misses drop periods, not scenario time)
    t_last = float((report / "adaptive_mod.csv").read_text().strip().splitlines()[-1].split(",")[0])
    assert t_last >= DURATION_S - 0.5 and r["steps"] >= 0.3 * DURATION_S * 30
    assert r["solver_failures"] == 0
    assert r["pos_rmse_after_10s_m"] < 0.7
    assert max(r["chatter"]["at_bound_fraction"][:3]) <= 0.05
    assert r["guard"]["longest_cycle_s"] <= 5.0
