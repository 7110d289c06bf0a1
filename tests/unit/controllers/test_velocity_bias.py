"""The reported velocity's drift against the reported position, estimated and taken out."""

import numpy as np

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack
from offboard.controllers.velocity_bias import BiasCorrectedStack, VelocityBias
from tests.conftest import CONFIG

DT = 1 / 30


def _fly(bias_of_t, seconds=30.0, tau=1.0, noise=0.0, seed=0):
    """A vehicle on the paper-like path whose reported velocity misses bias_of_t(t)."""
    rng = np.random.default_rng(seed)
    est = VelocityBias(tau)
    out = []
    for k in range(int(seconds / DT)):
        t = k * DT
        v_true = np.array([0.48 * np.cos(0.12 * t), 0.96 * np.cos(0.24 * t), 0.48 * np.cos(0.24 * t)])
        p = np.array([4 * np.sin(0.12 * t), 4 * np.sin(0.24 * t), 2 * np.sin(0.24 * t)])
        w = est.update(t, p + noise * rng.standard_normal(3), v_true - bias_of_t(t))
        out.append((t, w, bias_of_t(t)))
    return out


def test_a_constant_bias_is_found_within_a_few_time_constants():
    out = _fly(lambda t: np.array([0.15, -0.2, 0.05]))
    _, w, b = out[-1]
    np.testing.assert_allclose(w, b, atol=0.01)
    t5 = next(t for t, w, b in out if np.all(np.abs(w - b) < 0.03))
    assert t5 < 6.0


def test_a_drifting_bias_is_tracked_and_agreement_stays_near_zero():
    drift = lambda t: np.array([0.2 * np.sin(0.2 * t), 0.0, 0.0])
    late = [(w, b) for t, w, b in _fly(drift, 60.0) if t > 10]
    err = np.array([w[0] - b[0] for w, b in late])
    assert np.sqrt(np.mean(err**2)) < 0.06  # ~0.2 x 0.2 rad/s x 1.4 s of lag
    calm = [w for t, w, b in _fly(lambda t: np.zeros(3), 30.0, noise=0.02) if t > 5]
    assert np.max(np.abs(calm)) < 0.05


def test_the_same_measurement_twice_and_a_non_finite_one_change_nothing():
    est = VelocityBias(1.0)
    est.update(0.0, np.zeros(3), np.zeros(3))
    w1 = est.update(0.1, np.array([0.01, 0, 0]), np.zeros(3))
    np.testing.assert_array_equal(est.update(0.1, np.array([5.0, 0, 0]), np.zeros(3)), w1)
    np.testing.assert_array_equal(est.update(0.2, np.array([np.nan, 0, 0]), np.zeros(3)), w1)


def test_the_stack_sees_the_velocity_rotated_into_the_body_frame():
    config = load_config(CONFIG / "vehicles" / "px4-sih.toml")
    assert config.controller.velocity_bias_tau_s == 0.5
    # ArduCopter's drift is small, yet it holds mod's and adaptive_mod's offsets (docs/autopilots.md, 5)
    assert load_config(CONFIG / "vehicles" / "arducopter-sitl.toml").controller.velocity_bias_tau_s == 0.5
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = BiasCorrectedStack(
        ControlStack(ControllerKind.NOMINAL, config.vehicle, config.controller, scenario.reference), 1.0
    )
    stack.bias.w = np.array([0.0, 0.2, 0.0])  # 0.2 m/s north
    stack.bias._t = 0.0
    stack.bias._p = np.zeros(3)
    stack.bias._last = np.zeros(3)
    psi = np.pi / 2  # heading north: north is the body's forward
    nu = stack.corrected(0.0, np.array([0.0, 0.0, 5.0, psi]), np.zeros(4))
    np.testing.assert_allclose(nu, [0.2, 0.0, 0.0, 0.0], atol=1e-12)
    out = stack.step(DT, np.array([0.0, 0.0, 5.0, psi]), np.zeros(4))
    assert np.all(np.isfinite(out.mu))


def test_gaps_of_a_loaded_host_neither_ring_nor_diverge():
    # a loaded host can leave several periods between two control steps; one Euler step of omega * dt ~ 1
    # would ring or diverge
    rng = np.random.default_rng(1)
    est = VelocityBias(0.25)
    t, p = 0.0, np.zeros(3)
    for _ in range(400):
        dt = rng.choice([1 / 30, 0.2, 0.5])
        t += dt
        p = p + np.array([0.1, 0.0, 0.0]) * dt  # drifts 0.1 m/s east while reporting 0
        w = est.update(t, p, np.zeros(3))
    np.testing.assert_allclose(w, [0.1, 0.0, 0.0], atol=0.01)
