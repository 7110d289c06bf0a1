"""Adaptive law: the Lyapunov condition, the update direction, projection, closed-loop bounds."""

import numpy as np

from flightspec.vehicle import M100_XI
from offboard.estimators import AdaptiveGains, AdaptiveLaw
from offboard.model import DisturbedPlant, coriolis_C, inertia_M

DT = 1 / 30


def test_lyapunov_condition_holds_for_table_1_over_the_yaw_rate_range():
    """V = 1/2 sigma' P sigma + ...: V_dot = -sigma' P (M^-1 C + K_sigma) sigma needs the symmetric
    part positive definite for some diagonal P (docs/derivation.md). With the yaw column bound to the
    offset (a = b = 0 here) P = I is enough; with the printed one (xi2 = xi4 = 1 acting) it was not."""
    gains = AdaptiveGains()
    M_inv = np.linalg.inv(inertia_M(np.asarray(M100_XI)))
    P = np.diag([1.0, 1.0, 1.0, 10.0])

    def min_eig(P, omega):
        A = P @ (M_inv @ coriolis_C(np.asarray(M100_XI), np.array([0, 0, 0, omega])) + np.diag(gains.K_sigma))
        return np.linalg.eigvalsh(0.5 * (A + A.T)).min()

    printed = inertia_M(np.asarray(M100_XI))
    printed[0, 3], printed[1, 3] = M100_XI[1], M100_XI[3]  # eq. (4) as printed: yaw pushes x and y
    M_inv_printed = np.linalg.inv(printed)
    A = M_inv_printed @ coriolis_C(np.asarray(M100_XI), np.zeros(4)) + np.diag(gains.K_sigma)
    assert np.linalg.eigvalsh(0.5 * (A + A.T)).min() < 0  # indefinite with P = I
    for omega in np.linspace(-3.0, 3.0, 61):  # the configured yaw-rate bound
        assert min_eig(np.eye(4), omega) > 0.5, omega  # a margin, not the bare sign
        assert min_eig(P, omega) > 0.5, omega


def test_update_opposes_a_constant_push():
    """Vehicle pushed ahead of the reference -> sigma < 0 -> bias estimate goes negative (pulls back)."""
    law = AdaptiveLaw(M100_XI, (0, 0), AdaptiveGains(), DT)
    eta_d = np.zeros(4)
    out = None
    for _ in range(30):
        out = law.step(np.array([0.3, 0, 0, 0]), np.array([0.2, 0, 0, 0]), eta_d, np.zeros(4), np.zeros(4))
    assert out.sigma[0] < 0 and out.xi_hat[8] < 0
    assert out.mu_hat_u[0] < 0


def test_projection_keeps_parameters_in_bounds():
    gains = AdaptiveGains(
        gamma_inertia=(50.0,) * 4,
        gamma_damping=(50.0,) * 4,
        gamma_bias=(50.0,) * 4,
        bound_inertia=0.3,
        bound_damping=0.4,
        bound_bias=0.5,
        engage_error=(100.0,) * 4,
    )
    law = AdaptiveLaw(M100_XI, (0, 0), gains, DT)
    for _ in range(200):
        out = law.step(
            np.array([5.0, -5, 5, 1]),
            np.array([3.0, -2, 1, 0.5]),
            np.zeros(4),
            np.array([1.0, 1, 1, 0.2]),
            np.array([0.5, 0.5, 0.5, 0.1]),
        )
    assert np.all(np.abs(out.xi_hat[:4]) <= 0.3 + 1e-12)
    assert np.all(np.abs(out.xi_hat[4:8]) <= 0.4 + 1e-12)
    assert np.all(np.abs(out.xi_hat[8:]) <= 0.5 + 1e-12)
    assert np.isclose(np.abs(out.xi_hat[8:]).max(), 0.5)  # it did hit the bound


def test_law_stands_aside_far_from_the_reference():
    law = AdaptiveLaw(M100_XI, (0, 0), AdaptiveGains(), DT)
    out = law.step(np.array([0.0, 0, 1, 0]), np.zeros(4), np.array([0.0, 0, 6, 0]), np.zeros(4), np.zeros(4))
    assert out.mu_hat_u[2] == 0.0 and out.xi_hat[10] == 0.0


def test_adaptive_law_alone_is_bounded_and_rejects_a_constant_disturbance():
    """Closed loop with only the adaptive law (no NMPC): hover under a constant push."""
    plant = DisturbedPlant(M100_XI)
    law = AdaptiveLaw(M100_XI, (0, 0), AdaptiveGains(), DT)
    d = np.array([0.8, -0.5, 0.6, 0.3])
    x = np.zeros(8)
    history = []
    for k in range(int(60 / DT)):
        out = law.step(x[:4], x[4:], np.zeros(4), np.zeros(4), np.zeros(4))
        # the NMPC's idealised role in the derivation: mu_c = M nu_r_dot + C nu_r (here ~ C nu_r)
        nu_r = out.sigma + x[4:]
        mu = coriolis_C(np.asarray(M100_XI), nu_r) @ nu_r + out.mu_hat_u
        x = plant.step(x, mu, k * DT, DT, lambda t: d)
        history.append(np.abs(x[:4]).max())
    assert max(history) < 2.0  # bounded throughout
    np.testing.assert_allclose(x[:4], 0.0, atol=0.02)  # converged back to the reference
    np.testing.assert_allclose(-inertia_M(np.asarray(M100_XI)) @ out.xi_hat[8:], d, atol=0.02)
