"""Dead-time awareness: the predictor sees exactly what a delayed plant will do."""

import numpy as np

from flightspec.autopilot import ResponseSpec
from flightspec.vehicle import M100_XI
from offboard.controllers.delay import DelayCompensator, command_rate_limit
from offboard.model import DisturbedPlant

DT = 1 / 30


def test_prediction_over_the_dead_time_matches_a_delayed_plant():
    spec = ResponseSpec(dead_time_s=(0.5, 0.5, 0.3, 0.2))
    plant = DisturbedPlant(M100_XI, (0, 0), spec)
    comp = DelayCompensator(M100_XI, (0, 0), spec, DT)
    rng = np.random.default_rng(1)
    commands = rng.uniform(-1, 1, (200, 4))
    x = np.zeros(8)
    d = np.array([0.2, -0.1, 0.3, 0.05])
    states = [x]
    for k, mu in enumerate(commands):
        comp.record_sent(k * DT, mu)
        x = plant.step(x, mu, k * DT, DT, lambda t: d, substeps=30)
        states.append(x)
    # at step k = 150 (time t), commands up to k-1 were sent; the plan says commands k.. will be the
    # recorded ones: then the prediction must equal the plant's state max(delay) later
    k = 150
    comp.reset()
    for j in range(k):
        comp.record_sent(j * DT, commands[j])
    planned = np.vstack([commands[k - 1 : k + 40]])  # index 0 = sent last period
    pred = comp.predict(states[k], k * DT, d, planned)
    truth = states[k + comp.max_steps]
    # the predictor uses one RK4 step per period vs 30 sub-steps in the plant: ~1e-4 over 15 steps
    np.testing.assert_allclose(pred, truth, atol=2e-3)
    assert comp.max_steps == 15 and list(comp.delay_steps) == [15, 15, 9, 6]


def test_applied_command_is_the_one_sent_a_dead_time_ago():
    spec = ResponseSpec(dead_time_s=(0.1, 0.0, 0.2, 0.0))
    comp = DelayCompensator(M100_XI, (0, 0), spec, DT)
    for k in range(20):
        comp.record_sent(k * DT, np.full(4, float(k)))
    t_now = 20 * DT
    acted = comp.applied(t_now)
    # period [19, 20]*dt: axis 0 delayed 3 periods -> command 16; axis 1 none -> 19; axis 2: 6 -> 13
    np.testing.assert_allclose(acted[[0, 1, 2]], [16, 19, 13], atol=1e-9)


def test_rate_limit_follows_the_acceleration_limit():
    spec = ResponseSpec(accel_max=(2.5, 2.5, 2.0, 3.0))
    rate = command_rate_limit(M100_XI, spec, None)
    np.testing.assert_allclose(rate, [2.5 * 0.5941, 2.5 * 0.7040, 2.0 * 0.9365, 3.0 * 0.9752])
    assert np.all(np.isinf(command_rate_limit(M100_XI, ResponseSpec(), None)))
    np.testing.assert_allclose(command_rate_limit(M100_XI, spec, (1, 2, 3, 4)), [1, 2, 3, 4])
