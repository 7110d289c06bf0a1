"""Issue 9 over the wire: `sitl-plant` with an ArduPilot-like velocity loop (dead time,
acceleration and jerk limits), flown by `offboard run` as two processes: the observer-based
controllers stay stable (few steps at a bound, no limit cycle) and beat nominal."""

from __future__ import annotations

import pytest

from tests.conftest import CONFIG
from tests.integration.test_run import PAPER, results, start_plant, start_run

pytestmark = pytest.mark.integration

VEHICLE = CONFIG / "vehicles" / "arducopter-like.toml"
DURATION_S = 30.0


def _fly(spawn, free_instance, tmp_path, controller):
    inst = free_instance()
    plant = start_plant(spawn, inst, "--config", str(VEHICLE))
    report = tmp_path / controller
    run = start_run(spawn, inst, "--config", str(VEHICLE), "--controller", controller,
                    "--scenario", str(PAPER), "--duration", str(DURATION_S), "--report", str(report))
    rc = run.wait(timeout=150)
    assert rc == 0, run.output()[-3000:] + plant.output()[-2000:]
    plant.stop()
    return results(report)[1]


def test_arducopter_like_plant_over_udp(spawn, free_instance, tmp_path):
    flown = {c: _fly(spawn, free_instance, tmp_path, c) for c in ("nominal", "adaptive_mod")}
    am = flown["adaptive_mod"]
    assert max(am["chatter"]["at_bound_fraction"]) <= 0.05, am["chatter"]
    assert all(f is None for f in am["chatter"]["limit_cycle_hz"]), am["chatter"]
    assert flown["nominal"]["pos_rmse_after_10s_m"] >= 2 * am["pos_rmse_after_10s_m"], \
        {k: v["pos_rmse_after_10s_m"] for k, v in flown.items()}
