"""Momentum observer: first-order response with time constant 1/K_o to the applied disturbance."""

import numpy as np
import pytest

from flightspec.vehicle import M100_XI
from offboard.estimators import MomentumObserver
from offboard.model import DisturbedPlant

DT = 1 / 30


def _fly(observer, plant, mu_fn, d_fn, seconds):
    x = np.zeros(8)
    mu_prev = np.zeros(4)
    est, ts = [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        est.append(observer.step(x[4:], mu_prev))
        ts.append(t)
        mu = mu_fn(t, x)
        x = plant.step(x, mu, t, DT, d_fn)
        mu_prev = mu
    return np.array(ts), np.array(est)


# relative tolerance on tau per gain: about twice the error of the exact discretisation (linear
# interpolation of t63 between samples, growing with K_o dt), well below what a forward-Euler
# observer would show (its pole 1 - K_o dt instead of exp(-K_o dt) makes tau short by about K_o dt / 2)
TAU_RTOL = {3.0: 0.004, 6.0: 0.007, 12.0: 0.032}


@pytest.mark.parametrize("K_o", [3.0, 6.0, 12.0])
def test_step_response_is_first_order_with_time_constant_1_over_Ko(K_o):
    plant = DisturbedPlant(M100_XI)
    obs = MomentumObserver(M100_XI, (0, 0), [K_o] * 4, DT)
    step = np.array([1.0, -0.6, 0.8, 0.4])
    t_step = 1.0
    ts, est = _fly(
        obs,
        plant,
        lambda t, x: np.array([0.3, 0.0, 0.1, 0.05]),
        lambda t: step * (np.asarray(t) >= t_step)[..., None] if np.ndim(t) else step * (t >= t_step),
        4.0,
    )
    # Time to reach 63.2 % of the step, per axis, interpolated between samples.
    for axis in range(4):
        frac = est[:, axis] / step[axis]
        after = ts > t_step
        i = np.argmax(after & (frac >= 1 - np.exp(-1)))
        t63 = ts[i - 1] + (1 - np.exp(-1) - frac[i - 1]) / (frac[i] - frac[i - 1]) * DT
        # exact discretisation: at t_step + n dt the estimate is 1 - exp(-K_o n dt) of the step
        tau = t63 - t_step
        assert tau == pytest.approx(1 / K_o, rel=TAU_RTOL[K_o]), (axis, tau)
        np.testing.assert_allclose(est[-1, axis], step[axis], rtol=1e-3)


def test_observer_is_exact_for_constant_disturbance_while_moving_and_yawing():
    plant = DisturbedPlant(M100_XI)
    obs = MomentumObserver(M100_XI, (0, 0), [6.0] * 4, DT)
    d = np.array([0.5, -1.0, 0.7, 0.3])
    _, est = _fly(
        obs, plant, lambda t, x: np.array([1.0, 0.5 * np.sin(t), 0.2, 0.8 * np.cos(0.5 * t)]), lambda t: d, 6.0
    )
    # trapezoidal C nu over a period: small error while yawing (omega couples the axes)
    np.testing.assert_allclose(est[-1], d, atol=5e-3)


def test_non_finite_measurement_is_ignored():
    obs = MomentumObserver(M100_XI, (0, 0), [6.0] * 4, DT)
    obs.step(np.zeros(4), np.zeros(4))
    obs.step(np.array([np.nan, 0, 0, 0]), np.zeros(4))
    assert np.all(np.isfinite(obs.d_hat))


def test_restart_keeps_the_estimate_and_skips_the_gap():
    obs = MomentumObserver(M100_XI, (0.0, 0.0), (6.0,) * 4, 1 / 30)
    for _ in range(60):
        d = obs.step(np.zeros(4), -np.array([1.0, 0.0, 0.0, 0.0]))  # at rest under command -1: d = +1
    assert d[0] > 0.8
    obs.restart()
    # a large velocity jump across the gap must not be read as a disturbance
    after = obs.step(np.array([3.0, 0.0, 0.0, 0.0]), np.zeros(4))
    np.testing.assert_allclose(after, d)
