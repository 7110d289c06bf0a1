"""sitl_plant's own eq. (40) equals offboard's DisturbedPlant (the one test importing both)."""

import numpy as np
import pytest

from flightspec import load_scenario, load_vehicle
from offboard.model.plant import DisturbedPlant
from sitl_plant.physics import Params, rk4_step
from tests.conftest import CONFIG

CONTROL_DT = 1.0 / 30.0
SUBSTEPS = 10  # both integrate at h = 1/300 s


@pytest.mark.parametrize("offset_ab", [(0.0, 0.0), (0.12, -0.07)])
@pytest.mark.parametrize("scale_seed", [None, 3])
def test_same_trajectory_over_10_s(offset_ab, scale_seed):
    xi = np.array(load_vehicle(CONFIG / "m100.toml").xi)
    if scale_seed is not None:  # a plant whose xi differs from Table 1 (as a [plant] override makes)
        xi = xi * np.random.default_rng(scale_seed).uniform(0.7, 1.3, 19)
    dist = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance
    ref = DisturbedPlant(xi, offset_ab)
    ours = Params(tuple(float(v) for v in xi), *offset_ab)
    rng = np.random.default_rng(7)
    x_ref = np.array([0.5, -1.0, 3.0, 2.9, 0.3, -0.2, 0.1, 0.4])  # yaw near pi: wrap must not matter
    x_ours = tuple(float(v) for v in x_ref)
    h = CONTROL_DT / SUBSTEPS

    def d_tuple(t):
        return tuple(float(v) for v in dist.value(t))

    worst = 0.0
    for k in range(300):  # 10 s at 30 Hz
        mu = rng.uniform([-4, -4, -3, -2], [4, 4, 3, 2])  # a new command every control period
        t0 = k * CONTROL_DT
        x_ref = ref.step(x_ref, mu, t0, CONTROL_DT, dist.value, substeps=SUBSTEPS)
        for i in range(SUBSTEPS):
            x_ours = rk4_step(ours, x_ours, tuple(mu), t0 + i * h, h, d_tuple)
        worst = max(worst, float(np.max(np.abs(np.array(x_ours) - x_ref))))
    # Same equations, same steps: only floating-point round-off may differ (bound 1e-6).
    print(f"max |sitl - offboard| over 10 s: {worst:.2e}")
    assert worst < 1e-6, worst
    assert np.max(np.abs(x_ref[4:])) > 0.5  # the trajectory actually moved


def test_derivative_matches_at_random_states():
    xi = np.array(load_vehicle(CONFIG / "m100.toml").xi)
    from sitl_plant.physics import derivative

    rng = np.random.default_rng(1)
    for _ in range(200):
        ab = tuple(rng.uniform(-0.3, 0.3, 2))
        ref = DisturbedPlant(xi, ab)
        x = rng.uniform(-5, 5, 8)
        mu, d = rng.uniform(-4, 4, 4), rng.uniform(-2, 2, 4)
        ours = derivative(Params(tuple(xi), *ab), tuple(x), tuple(mu), tuple(d))
        np.testing.assert_allclose(ours, ref.derivative(x, mu, d), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("vehicle", ["m100.toml", "vehicles/arducopter-like.toml"])
def test_same_trajectory_through_the_autopilot_response_model(vehicle):
    """With [autopilot_response] (dead time, lag, accel/jerk limits) both plants still agree."""
    from flightspec.autopilot import ResponseSpec, VelocityLoop
    from sitl_plant.physics import Plant

    spec = load_vehicle(CONFIG / "vehicles" / "arducopter-like.toml")
    response = (
        spec.response
        if vehicle != "m100.toml"
        else ResponseSpec((0.3, 0.3, 0.2, 0.1), (0.1, 0.1, 0.05, 0.0), (2.5, 2.5, 2.5, 3.0), (5.0, 5.0, 5.0, 10.0))
    )
    assert response.active
    xi = load_vehicle(CONFIG / vehicle).xi
    dist = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance
    ref = DisturbedPlant(np.array(xi), (0.0, 0.0), response)
    ours = Plant(Params(tuple(xi)), (0.5, -1.0, 50.0, 2.9), (0.3, -0.2, 0.1, 0.4), response=VelocityLoop(response))
    x_ref = np.array(ours.state)
    h = CONTROL_DT / SUBSTEPS
    rng = np.random.default_rng(11)

    def d_tuple(t):
        return tuple(float(v) for v in dist.value(t))

    worst = 0.0
    for k in range(300):
        mu = tuple(float(v) for v in rng.uniform([-4, -4, -3, -2], [4, 4, 3, 2]))
        t0 = k * CONTROL_DT
        x_ref = ref.step(x_ref, np.array(mu), t0, CONTROL_DT, dist.value, substeps=SUBSTEPS)
        ours.command(t0, mu)
        for i in range(SUBSTEPS):
            t = t0 + i * h
            ours.step(mu, t, d_tuple, t=t)
        worst = max(worst, float(np.max(np.abs(np.array(ours.state) - x_ref))))
    print(f"max |sitl - offboard| over 10 s: {worst:.2e}")
    assert worst < 1e-6, worst
    assert np.max(np.abs(x_ref[4:])) > 0.5
