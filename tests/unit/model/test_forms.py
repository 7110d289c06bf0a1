"""The model's numpy and CasADi forms agree, and the regressor reproduces M nu_dot + C nu."""

import casadi as ca
import numpy as np
import pytest

from flightspec.vehicle import M100_XI
from offboard.model import DisturbedPlant, coriolis_C, inertia_M, kinematics_J, regressor_Y

RNG = np.random.default_rng(4)
OFFSETS = [(0.0, 0.0), (0.12, -0.07)]


def _casadi_value(fn, *args):
    syms = [ca.SX.sym(f"a{i}", np.size(a)) for i, a in enumerate(args)]
    f = ca.Function("f", syms, [fn(*syms)])
    return np.asarray(f(*args))


@pytest.mark.parametrize("offset", OFFSETS)
def test_numpy_and_casadi_forms_agree_on_random_states(offset):
    for _ in range(20):
        xi = RNG.uniform(0.2, 1.5, 19)
        nu = RNG.normal(0, 2, 4)
        psi = RNG.uniform(-4, 4)
        # machine precision: both forms evaluate the same expressions in double
        np.testing.assert_allclose(
            _casadi_value(lambda p: kinematics_J(p, offset), np.array([psi])), kinematics_J(psi, offset), atol=1e-12
        )
        np.testing.assert_allclose(_casadi_value(lambda x: inertia_M(x, offset), xi), inertia_M(xi, offset), atol=1e-12)
        np.testing.assert_allclose(
            _casadi_value(lambda x, v: coriolis_C(x, v, offset), xi, nu), coriolis_C(xi, nu, offset), atol=1e-12
        )


@pytest.mark.parametrize("offset", OFFSETS)
def test_regressor_identity(offset):
    for _ in range(50):
        xi = RNG.normal(0, 1, 19)
        nu, nu_dot = RNG.normal(0, 2, 4), RNG.normal(0, 3, 4)
        lhs = regressor_Y(nu_dot, nu, offset) @ xi
        rhs = inertia_M(xi, offset) @ nu_dot + coriolis_C(xi, nu, offset) @ nu
        np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_regressor_casadi_form_matches_numpy():
    nu, nu_dot = RNG.normal(0, 1, 4), RNG.normal(0, 1, 4)
    np.testing.assert_allclose(
        _casadi_value(lambda a, b: regressor_Y(a, b, (0.1, 0.2)), nu_dot, nu),
        regressor_Y(nu_dot, nu, (0.1, 0.2)),
        atol=1e-12,
    )


def test_kinematics_is_a_yaw_rotation_without_offsets():
    J = kinematics_J(0.7)
    np.testing.assert_allclose(J[:2, :2].T @ J[:2, :2], np.eye(2), atol=1e-12)
    np.testing.assert_allclose(J[:2, 3], 0.0)


def test_plant_steady_state_gain_is_C_inverse():
    """docs/paper.md: a constant command settles at C^-1 mu (1.68x forward for the M100)."""
    plant = DisturbedPlant(M100_XI)
    x = np.zeros(8)
    mu = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(30 * 20):
        x = plant.step(x, mu, k / 30, 1 / 30, lambda t: np.zeros(4))
    np.testing.assert_allclose(x[4], 1 / M100_XI[9], rtol=1e-3)  # 1/xi10 = 1.683
    assert abs(x[5]) < 1e-9 and abs(x[7]) < 1e-9


def test_plant_disturbance_adds_to_command():
    """M nu_dot + C nu = mu + d: a disturbance equals an equal extra command."""
    plant = DisturbedPlant(M100_XI)
    x = RNG.normal(0, 1, 8)
    d = np.array([0.3, -0.2, 0.5, 0.1])
    a = plant.derivative(x, np.zeros(4), d)
    b = plant.derivative(x, d, np.zeros(4))
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_yaw_acceleration_pushes_only_an_offset_point():
    """M's yaw column is bound to the offset as its yaw row is (docs/derivation.md, departure 1b):
    about its own centre (a = b = 0) a turn does not push the vehicle; with an offset it does."""
    xi = np.asarray(M100_XI)
    turn = np.array([0.0, 0.0, 0.0, 1.0])  # 1 rad/s^2 of yaw acceleration
    centred = np.linalg.solve(inertia_M(xi), inertia_M(xi) @ turn)
    assert np.allclose(inertia_M(xi) @ turn, [0, 0, 0, xi[8]]) and np.allclose(centred, turn)
    a, b = 0.12, -0.07
    np.testing.assert_allclose((inertia_M(xi, (a, b)) @ turn)[:2], [b * xi[1], a * xi[3]])
    # and the regressor's xi2 / xi4 columns vanish with the offset: not identifiable at a = b = 0
    Y = regressor_Y(np.array([0.3, -0.2, 0.1, 2.0]), np.zeros(4))
    assert Y[0, 1] == 0 and Y[1, 3] == 0
