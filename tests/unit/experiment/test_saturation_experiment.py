"""Experiment level at the bounds: the paper scenario with its disturbance x1.5
(config/scenarios/saturation-paper-x1.5.toml), shortened to 25 s (it holds the first saturated
stretch, 12-21 s, where an adaptive law without anti-windup winds up)."""

import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.metrics import summarize
from offboard.experiment.runner import ClosedLoop, RunSettings
from tests.conftest import CONFIG


@pytest.fixture(scope="module")
def saturated():
    config = load_config(CONFIG / "m100.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "saturation-paper-x1.5.toml")
    out = {}
    for name in ("mod", "adaptive_mod", "oracle"):
        loop = ClosedLoop(ControllerKind(name), config, scenario, RunSettings(duration_s=25.0))
        while not loop.done:
            loop.step()
        out[name] = summarize(loop.trace, config.controller.mu_max)
        out[name]["qp"] = dict(loop.stack.nmpc.solver.qp_stats)
    return out


@pytest.mark.slow
def test_adaptive_mod_at_the_bounds_is_no_worse_than_mod_or_the_oracle(saturated):
    after = {k: v["pos_rmse_after_10s_m"] for k, v in saturated.items()}
    assert after["adaptive_mod"] <= 1.1 * after["mod"], after
    assert after["adaptive_mod"] <= 1.2 * after["oracle"], after
    assert after["adaptive_mod"] < 2.0, after


@pytest.mark.slow
def test_saturated_flight_plans_at_the_bound_without_fallbacks(saturated):
    for name, r in saturated.items():
        assert r["solver_fallbacks"] == {"shifted": 0, "hold": 0}, name
        assert r["solver_failures"] == 0, name
        assert r["saturated_fraction"] > 0.3, name  # the bounds really bind
        assert r["qp"]["bounded"] > 200, name  # and HPIPM solved those QPs
    assert saturated["adaptive_mod"]["at_projection_limit_fraction"] == 0.0
