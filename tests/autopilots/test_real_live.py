"""`offboard run --live` on the real autopilots: PX4 SIH and ArduCopter SITL (their default
parameters, the shipped vehicle files), four goals a few metres apart sent with `offboard goto
--wait`, then a land request.

Needs OFFBOARD_PX4_SITL / OFFBOARD_ARDUPILOT_SITL (skipped with the reason otherwise). Asserted:
every arrival within 0.3 m and held near it, no limit cycle (the report's guard and chatter), the
flight ends in the landing hand-back (landed and disarmed). Real time: a minute or two each.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.autopilots.autopilots import arducopter, px4_sih  # noqa: F401  (fixtures)
from tests.conftest import CONFIG, wait_for
from tests.integration.live_flight import LiveFlight, fly_four_goals, four_goal_figures

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TOLERANCE_M = 0.3


def _check(f: LiveFlight, label: str, handback: str):
    fly_four_goals(f, 2.0)
    rc, out = f.cli("land", "--wait", "--timeout", "30")
    assert rc == 0, out
    rc, log, r, cols = f.finish(timeout_s=120)
    assert rc == 0, log[-4000:]
    goals, errs = four_goal_figures(r, cols)
    arrival_errors = [a["error_m"] for a in goals]
    print(
        f"{label}: arrivals {[round(a['t_arrived_s'] - a['t_command_s'], 2) for a in goals]} s after the command, "
        f"error at arrival {arrival_errors} m, held within {np.round(errs, 3).tolist()} m; "
        f"guard {json.dumps(r['guard'])}, chatter {json.dumps(r['chatter'])}"
    )
    assert len(goals) == 4 and max(arrival_errors) <= TOLERANCE_M
    assert max(errs) <= 1.0  # held near it (the autopilot's own loop leaves a residual; reported above)
    assert r["guard"]["longest_cycle_s"] <= 5.0  # never cycling for long
    assert r["solver_failures"] == 0
    assert handback in log and "landed and disarmed" in log, log[-3000:]
    assert r["stop_reason"] == "completed"


def test_live_goals_on_real_px4(px4_sih, spawn, tmp_path):  # noqa: F811
    f = LiveFlight(
        spawn,
        tmp_path,
        "adaptive_mod",
        "px4live",
        CONFIG / "vehicles" / "px4-sih.toml",
        ("--instance", str(px4_sih.instance)),
        tolerance_m=TOLERANCE_M,
    )
    f.wait_live(150)
    _check(f, "real PX4", "AUTO.LAND")


def test_live_goals_on_real_ardupilot(arducopter, spawn, tmp_path):  # noqa: F811
    f = LiveFlight(
        spawn,
        tmp_path,
        "adaptive_mod",
        "aplive",
        CONFIG / "vehicles" / "arducopter-sitl.toml",
        ("--connect", arducopter.companion_url, "--stream-timeout", "120"),
        tolerance_m=TOLERANCE_M,
    )
    # ArduPilot's UDP client stops sending to a closed port: the companion listens first
    assert wait_for(lambda: "offboard run:" in f.run.output(), 60), f.run.output()
    arducopter.start()
    f.wait_live(240)
    _check(f, "real ArduPilot", "LAND")
