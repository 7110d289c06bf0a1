"""RTI tracks as IPOPT does: the position-RMSE ratio rti / ipopt per flight controller, pinned.

The first 5 s of the paper scenario (the start, 5 m below and 3 m behind the reference, is
where one Gauss-Newton step per period lags a converged solve most), with the default SQP
settings. MEASURED holds the ratios this pins; each bound is twice the departure from 1, with
a floor of 5e-4."""

from __future__ import annotations

from dataclasses import replace

import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import FLIGHT_CONTROLLERS, ControllerKind
from offboard.experiment.metrics import summarize
from offboard.experiment.runner import RunSettings, run_closed_loop
from tests.conftest import CONFIG

SECONDS = 5.0
MEASURED = {"nominal": 1.00017, "adaptive": 0.99994, "mod": 1.00005, "adaptive_mod": 1.00014}


def _rmse(kind: str, solver: str) -> float:
    config = load_config(CONFIG / "m100.toml")
    config = replace(config, controller=replace(config.controller, solver=solver))
    trace = run_closed_loop(
        ControllerKind(kind), config, load_scenario(CONFIG / "scenarios" / "paper.toml"), RunSettings(SECONDS)
    )
    return summarize(trace, config.controller.mu_max)["pos_rmse_m"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", FLIGHT_CONTROLLERS)
def test_rti_over_ipopt_tracking_ratio(kind):
    ratio = _rmse(kind, "rti") / _rmse(kind, "ipopt")
    print(f"{kind}: rti / ipopt position RMSE over {SECONDS:g} s = {ratio:.5f}")
    bound = max(2 * abs(MEASURED[kind] - 1), 5e-4)
    assert abs(ratio - 1) <= bound, (kind, ratio, MEASURED[kind])
