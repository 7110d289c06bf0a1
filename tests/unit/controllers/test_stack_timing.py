"""Which instants the stack samples the reference at, behind an autopilot's dead time and an old state.

The prediction rolls the measured state over the dead time, so the plan must be compared with the
reference at the instant the command starts to act; the tracking error is the state against the
reference at the state's own instant. Judging a delayed state by the look-ahead reference (as before)
added |v_ref| x (dead time + age) to every error: ~0.2 m on the paper reference behind PX4's 0.22 s."""

from __future__ import annotations

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack
from tests.conftest import CONFIG


class SpyReference:
    """The scenario's reference, remembering the instants it was asked for."""

    def __init__(self, inner):
        self.inner = inner
        self.asked: list[np.ndarray] = []

    def sample(self, t):
        self.asked.append(np.atleast_1d(np.asarray(t, float)).copy())
        return self.inner.sample(t)


@pytest.fixture(scope="module")
def px4():
    return load_config(CONFIG / "vehicles" / "px4-sih.toml"), load_scenario(CONFIG / "scenarios" / "paper.toml")


@pytest.mark.parametrize("age_s", [0.0, 0.15])
def test_plan_starts_when_the_command_acts_and_the_error_is_judged_at_the_state_time(px4, age_s):
    config, scenario = px4
    spy = SpyReference(scenario.reference)
    stack = ControlStack(ControllerKind.NOMINAL, config.vehicle, config.controller, spy)
    shift = stack.delay.horizon_shift_s
    assert shift > 0.2  # PX4's ~0.22 s x dead time, in whole periods
    t = 12.0
    out = stack.step(t, scenario.reference.sample(t - age_s).eta, np.zeros(4), state_age_s=age_s)
    asked = np.concatenate(spy.asked)
    plan = t - age_s + shift + np.arange(stack.N + 1) * stack.dt
    assert np.allclose(np.sort(asked[1:]), plan)  # the horizon, from when the command acts
    assert asked[0] == pytest.approx(t - age_s)  # and the state's own instant
    np.testing.assert_allclose(out.eta_ref, scenario.reference.sample(t - age_s).eta, atol=1e-12)
    # a vehicle exactly on the reference at its measurement time has no tracking error
    e = out.eta_ref - scenario.reference.sample(t - age_s).eta
    assert np.abs(e).max() < 1e-12


def test_without_dead_time_or_age_the_plan_starts_now():
    config = load_config(CONFIG / "m100.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    spy = SpyReference(scenario.reference)
    stack = ControlStack(ControllerKind.NOMINAL, config.vehicle, config.controller, spy)
    assert stack.delay.horizon_shift_s == 0.0
    out = stack.step(4.0, scenario.reference.sample(4.0).eta, np.zeros(4))
    asked = np.concatenate(spy.asked)
    assert asked[0] == asked[1] == 4.0
    np.testing.assert_allclose(out.eta_ref, scenario.reference.sample(4.0).eta, atol=1e-12)


def test_a_measured_link_round_trip_joins_the_prediction_but_does_not_slow_the_observer():
    from dataclasses import replace

    config = load_config(CONFIG / "m100.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    linked = replace(config.controller, link_round_trip_s=0.3)
    stack = ControlStack(ControllerKind.MOD, config.vehicle, linked, scenario.reference)
    assert stack.delay.max_steps == 9 and stack.delay.horizon_shift_s == pytest.approx(0.3)
    np.testing.assert_allclose(stack.observer.K_o, config.controller.K_o)  # 6 rad/s, not 0.35 / 0.3
    # the same 0.3 s as the autopilot's own (uncertain) dead time caps the observer's bandwidth
    from flightspec.autopilot import ResponseSpec

    told = replace(config.controller, prediction=ResponseSpec((0.3,) * 4, (0.0,) * 4))
    slowed = ControlStack(ControllerKind.MOD, config.vehicle, told, scenario.reference)
    assert slowed.delay.max_steps == 9
    np.testing.assert_allclose(slowed.observer.K_o, 0.35 / 0.3)
