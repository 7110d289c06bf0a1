"""ApproachLaw: reaches the start on the paper's model under the paper's disturbance; bounded."""

import numpy as np

from flightspec import load_scenario
from flightspec.vehicle import M100_XI
from offboard.config import load_config
from offboard.controllers.approach import ApproachLaw
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.model import DisturbedPlant
from tests.conftest import CONFIG

DT = 1 / 30
MU_MAX = np.array([4.0, 4.0, 5.0, 3.0])


def fly(disturbance, seconds=20.0, target=(0.0, 0.0, 1.0, 0.0), x0=None, plant=None, floor=None, law=None):
    law = law or ApproachLaw(M100_XI, (0.0, 0.0), (6.0,) * 4, DT, MU_MAX)
    plant = plant or DisturbedPlant(M100_XI, (0.0, 0.0))
    x = np.zeros(8) if x0 is None else np.asarray(x0, float)
    mu = np.zeros(4)
    mus, zs = [], []
    for k in range(int(seconds / DT)):
        mu = law.step(x[:4], x[4:], target, mu)
        if floor is not None:  # as the flight loop sends it
            mu = floor.clamp_floor(mu, x[:4], law.observer.d_hat[2], M100_XI[15], x[6])
        mus.append(mu)
        x = plant.step(x, mu, k * DT, DT, disturbance, 10)
        zs.append(x[2])
    fly.min_z = min(zs)
    return x, np.array(mus)


def test_paper_disturbance_from_lift_off_leaves_no_offset():
    d = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance.value
    x, mus = fly(d, x0=[0, 0, 0.5, 0, 0, 0, 0, 0])
    # a plain P law at gain 0.8 would sit |d|/(0.8 C) ~ 2.6 m off in z: the observer removes it
    np.testing.assert_allclose(x[:3], [0.0, 0.0, 1.0], atol=0.2)
    assert abs(x[3]) < 0.1
    assert np.all(np.abs(mus) <= MU_MAX + 1e-12)


def test_bang_bang_against_a_vehicle_it_does_not_model_restarts_a_slow_observer():
    # m100.toml's law on ArduCopter's identified response (a dead time the file does not declare, a
    # faster vertical response): at 6 rad/s the observer drives z from bound to bound and, without the
    # watch, the vehicle into the ground; with it the law settles above the floor
    ap = load_config(CONFIG / "vehicles" / "arducopter-sitl.toml").vehicle
    calm = lambda t: np.zeros(4)  # noqa: E731
    law = ApproachLaw(M100_XI, (0.0, 0.0), (6.0,) * 4, DT, MU_MAX)
    x, _ = fly(
        calm,
        30.0,
        x0=[0, 0, 2.5, 0, 0, 0, 0, 0],
        plant=DisturbedPlant(ap.xi, (0.0, 0.0), ap.response),
        floor=SafetyMonitor(SafetyLimits()),
        law=law,
    )
    assert len(law.events) == 1 and "bound to bound on z" in law.events[0] and "1 rad/s" in law.events[0]
    assert np.all(law.observer.K_o == 1.0)
    np.testing.assert_allclose(x[:3], [0.0, 0.0, 1.0], atol=0.05)
    assert fly.min_z > 0.3  # the floor is 0.5 m: below it only by what the vertical lag lets through
    # on the vehicle it models, under the paper's disturbance from lift-off, it never fires
    law = ApproachLaw(M100_XI, (0.0, 0.0), (6.0,) * 4, DT, MU_MAX)
    d = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance.value
    fly(d, x0=[0, 0, 2.5, 0, 0, 0, 0, 0], law=law)
    assert not law.events


def test_speed_is_bounded_without_disturbance():
    x, mus = fly(lambda t: np.zeros(4), seconds=3.0, target=(30.0, 0.0, 1.0, 0.0), x0=[0, 0, 1, 0, 0, 0, 0, 0])
    assert 0.8 < x[4] * 1.0 <= 1.05  # forward speed settles at the 1 m/s bound (model gain inverted)


def test_desired_velocity_is_in_the_body_frame():
    law = ApproachLaw(M100_XI, (0.0, 0.0), (6.0,) * 4, DT, MU_MAX, kp_1_s=1.0, speed_max_m_s=10.0)
    # facing north (psi = pi/2), target 1 m east: move to the right, i.e. negative u_m
    nu_d = law.desired_nu([0.0, 0.0, 1.0, np.pi / 2], [1.0, 0.0, 1.0, np.pi / 2])
    np.testing.assert_allclose(nu_d, [0.0, -1.0, 0.0, 0.0], atol=1e-12)
