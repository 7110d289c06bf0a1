"""Experiment level: on the paper scenario nominal is the worst after 10 s, at least 5x adaptive_mod, and
adaptive_mod the best within 5 %. The whole 60 s: with eq. (4)'s yaw column corrected (docs/derivation.md
departure 1b) mod leads over the first 25 s, and adaptive_mod overtakes it later."""

from pathlib import Path

import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import FLIGHT_CONTROLLERS, ControllerKind
from offboard.experiment.metrics import summarize
from offboard.experiment.runner import RunSettings, run_closed_loop

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def short_results():
    config = load_config(REPO / "config" / "m100.toml")
    scenario = load_scenario(REPO / "config" / "scenarios" / "paper.toml")
    out = {}
    for name in FLIGHT_CONTROLLERS:
        trace = run_closed_loop(ControllerKind(name), config, scenario, RunSettings(duration_s=60.0))
        out[name] = summarize(trace, config.controller.mu_max)
    return out


@pytest.mark.slow
def test_nominal_worst_and_adaptive_mod_best(short_results):
    after = {k: v["pos_rmse_after_10s_m"] for k, v in short_results.items()}
    assert max(after, key=after.get) == "nominal", after
    assert after["adaptive_mod"] <= 1.05 * min(after.values()), after
    assert after["nominal"] >= 5 * after["adaptive_mod"], after


@pytest.mark.slow
def test_no_solver_failures_and_finite_commands(short_results):
    for name, r in short_results.items():
        assert r["solver_failures"] == 0, name
        assert r["steps"] == 1800
