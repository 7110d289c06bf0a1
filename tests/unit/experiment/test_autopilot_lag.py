"""On a plant with an ArduPilot-like velocity loop (dead time, acceleration and jerk
limits) the observer-based controllers stay stable and beat nominal; a wrong delay belief
degrades gracefully."""

from dataclasses import replace
from pathlib import Path

import pytest

from flightspec import load_scenario
from flightspec.autopilot import ResponseSpec
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.metrics import summarize
from offboard.experiment.runner import RunSettings, run_closed_loop

REPO = Path(__file__).resolve().parents[3]
DURATION_S = 60.0  # the whole paper scenario (rti-jit: a few seconds per flight)


def _fly(name, config, scenario):
    trace = run_closed_loop(ControllerKind(name), config, scenario, RunSettings(duration_s=DURATION_S))
    return summarize(trace, config.controller.mu_max)


@pytest.fixture(scope="module")
def setup():
    return (
        load_config(REPO / "config" / "vehicles" / "arducopter-like.toml"),
        load_scenario(REPO / "config" / "scenarios" / "paper.toml"),
    )


def _stable(result):
    chatter = result["chatter"]
    return max(chatter["at_bound_fraction"]) <= 0.05 and all(f is None for f in chatter["limit_cycle_hz"])


@pytest.mark.slow
def test_observer_controllers_are_stable_and_beat_nominal(setup):
    config, scenario = setup
    results = {n: _fly(n, config, scenario) for n in ("nominal", "mod", "adaptive_mod")}
    for name in ("mod", "adaptive_mod"):
        assert _stable(results[name]), (name, results[name]["chatter"])
    assert results["nominal"]["pos_rmse_after_10s_m"] >= 2 * results["adaptive_mod"]["pos_rmse_after_10s_m"], {
        k: v["pos_rmse_after_10s_m"] for k, v in results.items()
    }


# told half / double the dead time, adaptive_mod's RMSE after 10 s: ~2x the README's figures
WRONG_DELAY_RMSE_MAX_M = {0.5: 1.6, 2.0: 4.2}


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_wrong_delay_belief_stays_stable(setup, factor):
    config, scenario = setup
    told = config.vehicle.response.scaled_delay(factor)
    wrong = replace(
        config, controller=replace(config.controller, prediction=ResponseSpec(told.dead_time_s, told.lag_s))
    )
    result = _fly("adaptive_mod", wrong, scenario)
    print(f"told {factor:g} x the dead time: rmse after 10 s {result['pos_rmse_after_10s_m']:.3f} m")
    assert _stable(result), result["chatter"]
    assert result["pos_rmse_after_10s_m"] < WRONG_DELAY_RMSE_MAX_M[factor]
