"""Behind a dead time the prediction rolls the commands that will be sent, the adaptive part included.

An axis whose dead time is shorter than the roll (z and yaw behind the 6-DoF plant's 0.3 s horizontal
dead time) is predicted partly with the NMPC's plan. What is sent is that plan plus the adaptive
correction; rolling the plan alone puts the predicted state off by the correction, the law reads that as
tracking error and integrates against itself (the z bias drifting, a steady z error;
docs/physics-rigid-body.md). The numpy path is spied on here; the
compiled path takes the same planned commands (ControlStack._planned_commands) and is held equal to
the numpy one by test_step_function."""

from __future__ import annotations

import numpy as np

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack
from tests.conftest import CONFIG


def test_the_planned_inputs_of_the_prediction_carry_the_adaptive_correction():
    config = load_config(CONFIG / "vehicles" / "rigid-body-prior.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = ControlStack(
        ControllerKind.ADAPTIVE_MOD, config.vehicle, config.controller, scenario.reference, compiled_step=False
    )
    assert stack.delay.delay_steps[2] < stack.delay.max_steps  # z is rolled partly on the plan
    seen = []
    predict = stack.delay.predict
    stack.delay.predict = lambda x, t, d, planned: seen.append(planned) or predict(x, t, d, planned)
    t = 12.0
    off = scenario.reference.sample(t).eta + np.array([0.3, -0.2, 0.4, 0.0])  # off the reference: sigma != 0
    first = stack.step(t, off, np.zeros(4))
    plan = stack.nmpc.planned_inputs()
    assert np.abs(first.mu_adaptive[2]) > 1e-3
    stack.step(t + stack.dt, off, np.zeros(4))
    np.testing.assert_allclose(seen[-1], plan + first.mu_adaptive, atol=1e-12)


def test_without_the_adaptive_law_the_plan_is_rolled_as_it_is():
    config = load_config(CONFIG / "vehicles" / "rigid-body-prior.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = ControlStack(ControllerKind.MOD, config.vehicle, config.controller, scenario.reference, compiled_step=False)
    seen = []
    predict = stack.delay.predict
    stack.delay.predict = lambda x, t, d, planned: seen.append(planned) or predict(x, t, d, planned)
    eta = scenario.reference.sample(12.0).eta
    stack.step(12.0, eta, np.zeros(4))
    plan = stack.nmpc.planned_inputs()
    stack.step(12.0 + stack.dt, eta, np.zeros(4))
    np.testing.assert_allclose(seen[-1], plan, atol=1e-12)
