import math

import pytest

from flightspec import load_vehicle
from sitl_plant.physics import Params, Plant
from tests.conftest import CONFIG

XI = load_vehicle(CONFIG / "m100.toml").xi


def _fly(plant, mu, seconds, t_dist=None, dist=None):
    for _ in range(int(round(seconds / plant.h))):
        plant.step(mu, t_dist, dist or (lambda t: (0.0, 0.0, 0.0, 0.0)))


def test_steady_state_gain_is_c_inverse():
    # in the air, a constant forward command settles at mu / xi10 (1.68x for the M100)
    p = Plant(Params(XI), (0, 0, 10, 0))
    _fly(p, (1.0, 0.0, 0.0, 0.0), 15.0)
    assert p.nu[0] == pytest.approx(1 / XI[9], rel=1e-4)
    assert p.eta[0] > 15 and abs(p.eta[1]) < 1e-9  # heading east (psi 0): x grows


def test_ground_disarmed_nothing_moves():
    p = Plant(Params(XI), (1.0, 2.0, 0.0, 0.3))
    for _ in range(300):
        p.step((3.0, 3.0, 3.0, 1.0), 0.0, lambda t: (5.0, 5.0, 5.0, 5.0), motors_on=False)
    assert p.state == (1.0, 2.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0)


def test_on_ground_no_climb_no_slide_then_lift_off():
    p = Plant(Params(XI), (0.0, 0.0, 0.0, 0.0))
    _fly(p, (2.0, 0.0, -1.0, 0.5), 1.0)
    assert p.state[:4] == (0.0, 0.0, 0.0, 0.0) and p.on_ground
    _fly(p, (0.0, 0.0, 1.0, 0.0), 1.0)
    assert p.eta[2] > 0.3 and not p.on_ground


def test_touchdown_stops_at_the_ground():
    p = Plant(Params(XI), (0.0, 0.0, 1.0, 0.0))
    _fly(p, (0.0, 0.0, -2.0, 0.0), 3.0)
    assert p.eta[2] == 0.0 and p.nu == (0.0, 0.0, 0.0, 0.0) and p.on_ground


def test_integration_step_must_be_at_least_200_hz():
    with pytest.raises(ValueError):
        Plant(Params(XI), h=1 / 100)
    with pytest.raises(ValueError):
        Params(XI[:5])


def test_disturbance_added_to_the_command():
    # M nu' + C nu = mu + d: with mu = -d the vehicle does not move
    p = Plant(Params(XI), (0, 0, 10, 0))
    d = (1.0, -0.5, 0.3, 0.2)
    _fly(p, tuple(-v for v in d), 5.0, t_dist=0.0, dist=lambda t: d)
    assert max(abs(v) for v in p.nu) < 1e-12 and p.last_d == d
    assert math.isfinite(p.eta[0]) and p.is_finite()
