"""Each symbolic form in controllers/step_function.py against the numpy function it mirrors.

The compiled period is a second copy of the numpy step, written in CasADi symbols; a change to
an estimator has to be made in both. One test per mirrored function feeds both forms the same
random inputs and asserts they agree, so a change made to one form alone fails here, naming the
function (test_step_function.py then holds the two paths equal over whole flights).

Tolerances: the two forms are the same equations in a different order of floating-point
operations (CasADi's expression graph, numpy's solves and matrix products), so they agree to
rounding, a few ulp of values of order 1-100; 1e-9 leaves room for that and none for a changed
term (the smallest term a change could touch is of order 1e-3 on these inputs).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from flightspec import load_scenario
from flightspec.autopilot import ResponseSpec
from flightspec.vehicle import M100_XI
from offboard.controllers.delay import DelayCompensator
from offboard.controllers.feedforward import Feedforward
from offboard.controllers.ocp import OcpSpec
from offboard.controllers.step_function import (
    adaptive_step,
    feedforward_node,
    observer_step,
    predict,
    symbolic_reference,
    unwrap_near,
)
from offboard.estimators import AdaptiveGains, AdaptiveLaw, MomentumObserver
from offboard.frames import wrap_pi
from tests.conftest import CONFIG

DT = 1 / 30
OFFSET = (0.12, -0.07)  # an offset centre of gravity: every term of J and C in play
TOL = 1e-9  # see the module docstring
TRIALS = 50


def _sx_function(build, *sizes):
    """build(*symbols) -> outputs, as a numeric function of numpy vectors."""
    syms = [ca.SX.sym(f"a{k}", n) for k, n in enumerate(sizes)]
    outs = build(*syms)
    outs = outs if isinstance(outs, (tuple, list)) else (outs,)
    fn = ca.Function("mirror", syms, [ca.vertcat(*[ca.SX(o) for o in outs])])
    return lambda *args: np.asarray(fn(*args)).ravel()


def test_observer_step_mirrors_the_momentum_observer():
    rng = np.random.default_rng(1)
    obs = MomentumObserver(M100_XI, OFFSET, (6.0, 5.0, 4.0, 3.0), DT)
    sx = _sx_function(
        lambda *a: observer_step(M100_XI, OFFSET, obs.alpha, DT, *a),
        *(4, 4, 4, 4, 1, 4),
    )
    for trial in range(TRIALS):
        nu, mu = rng.normal(0, 2, 4), rng.normal(0, 3, 4)
        d_hat, p_prev, cnu_prev = rng.normal(0, 1, 4), rng.normal(0, 3, 4), rng.normal(0, 1, 4)
        has_prev = trial % 5 != 0  # now and then the first step after a (re)start
        obs.load_state(d_hat.copy(), p_prev.copy(), cnu_prev.copy())
        if not has_prev:
            obs.restart()
        want = obs.step(nu, mu)
        got = sx(nu, mu, p_prev, cnu_prev, [float(has_prev)], d_hat)
        np.testing.assert_allclose(got[:4], want, rtol=0, atol=TOL)
        np.testing.assert_allclose(got[4:], np.concatenate(obs.last_sample), rtol=0, atol=TOL)


def test_predict_mirrors_the_dead_time_rollout():
    rng = np.random.default_rng(2)
    belief = ResponseSpec(dead_time_s=(0.1, 0.2, 0.1, 0.15), lag_s=(0.05, 0.0, 0.0, 0.03))
    delay = DelayCompensator(M100_XI, OFFSET, belief, DT)
    spec = OcpSpec(tuple(M100_XI), OFFSET, 10, DT, (1.0,) * 4, (1.0,) * 4, (0.0,) * 4, (4.0,) * 4, (5.0,) * 4)
    steps = delay.max_steps
    assert steps >= 3
    F = spec.discrete_dynamics()
    sx = _sx_function(lambda x, acting, d: predict(F, x, acting, d, steps), 8, 4 * steps, 4)
    for trial in range(TRIALS):
        delay.reset()
        for k in range(trial % (steps + 2)):  # histories shorter and longer than the dead time
            delay.record_sent(k * DT, rng.normal(0, 2, 4))
        planned = rng.normal(0, 2, (10, 4)) if trial % 3 else None
        x, d = np.concatenate([rng.normal(0, 5, 4), rng.normal(0, 2, 4)]), rng.normal(0, 1, 4)
        want = delay.predict(x, 1.0, d, planned)
        acting = np.concatenate([delay.acting_input(j, planned) for j in range(steps)])
        np.testing.assert_allclose(sx(x, acting, d), want, rtol=0, atol=TOL)


def test_adaptive_step_mirrors_the_adaptive_law():
    rng = np.random.default_rng(3)
    gains = AdaptiveGains(gamma_inertia=(0.4,) * 4, gamma_damping=(0.3,) * 4, leakage=0.05)
    law = AdaptiveLaw(M100_XI, OFFSET, gains, DT)
    sx = _sx_function(
        lambda eta, nu, e_d, e_dot, e_ddot, xi_hat, w, unapplied, sat: adaptive_step(
            law, eta, nu, (e_d, e_dot, e_ddot), xi_hat, w, unapplied, sat
        ),
        *(4, 4, 4, 4, 4, 12, 4, 4, 4),
    )
    for trial in range(TRIALS):
        eta = rng.normal(0, 3, 4)
        nu = rng.normal(0, 1.5, 4)
        # near the reference (the gate open) in most trials, beyond engage_error in some
        eta_d = eta + rng.normal(0, 0.6 if trial % 4 else 3.0, 4)
        e_dot, e_ddot = rng.normal(0, 1, 4), rng.normal(0, 0.5, 4)
        xi_hat = rng.uniform(-1, 1, 12) * law.bounds
        xi_hat[rng.random(12) < 0.2] = 0.0  # the saturation branch treats zero apart
        xi_hat = np.where(rng.random(12) < 0.1, law.bounds, xi_hat)  # at a bound: the projection's leakage
        weight = rng.uniform(0, 1, 4)
        unapplied = np.where(rng.random(4) < 0.5, rng.normal(0, 0.5, 4), 0.0)
        saturated = rng.random(4) < 0.3
        law.reset()
        law.load_state(xi_hat.copy(), weight.copy())
        out = law.step(eta, nu, eta_d, e_dot, e_ddot, unapplied=unapplied, saturated=saturated)
        got = sx(eta, nu, eta_d, e_dot, e_ddot, xi_hat, weight, unapplied, saturated.astype(float))
        np.testing.assert_allclose(got[0:4], out.mu_hat_u, rtol=0, atol=TOL)
        np.testing.assert_allclose(got[4:8], out.d_hat, rtol=0, atol=TOL)
        np.testing.assert_allclose(got[8:20], out.xi_hat, rtol=0, atol=TOL)
        np.testing.assert_allclose(got[20:24], law.feedback_weight, rtol=0, atol=TOL)
        assert bool(got[24]) == out.at_limit


def test_feedforward_node_mirrors_the_feedforward():
    rng = np.random.default_rng(4)
    ff = Feedforward(M100_XI, OFFSET)
    sx = _sx_function(lambda psi, v, acc: feedforward_node(M100_XI, OFFSET, psi[0], v, acc), 1, 4, 4)
    psi = rng.uniform(-4, 4, TRIALS)
    v, acc = rng.normal(0, 2, (TRIALS, 4)), rng.normal(0, 1, (TRIALS, 4))
    want = ff(psi, v, acc)
    for k in range(TRIALS):
        np.testing.assert_allclose(sx([psi[k]], v[k], acc[k]), want[k], rtol=0, atol=TOL)


def test_unwrap_near_mirrors_the_stacks_yaw_unwrap():
    rng = np.random.default_rng(5)
    n = 31
    sx = _sx_function(lambda psi0, psi_d: unwrap_near(psi0[0], [psi_d[k] for k in range(n)]), 1, n)
    for _ in range(TRIALS):
        psi0 = rng.uniform(-10, 10)
        # a yaw reference wrapped to (-pi, pi], with turns of either sign and jumps across the wrap
        psi_d = wrap_pi(np.cumsum(rng.normal(0, 1.2, n)) + rng.uniform(-np.pi, np.pi))
        want = psi0 + np.unwrap(wrap_pi(psi_d - psi0))
        np.testing.assert_allclose(sx([psi0], psi_d), want, rtol=0, atol=TOL)


@pytest.mark.parametrize("scenario_file", ["paper.toml", "lemniscate.toml", "saturation-x-yaw.toml"])
def test_symbolic_reference_mirrors_the_reference(scenario_file):
    reference = load_scenario(CONFIG / "scenarios" / scenario_file).reference
    t = ca.SX.sym("t")
    sym = symbolic_reference(reference, t)
    if sym is None:
        pytest.skip(f"{scenario_file}: no symbolic form (sampled in numpy)")
    fn = ca.Function("ref", [t], [ca.vertcat(*sym)])
    times = np.random.default_rng(6).uniform(0, 120, TRIALS)
    want = reference.sample(times)
    for k, tk in enumerate(times):
        got = np.asarray(fn(tk)).ravel()
        np.testing.assert_allclose(got[0:4], want.eta[k], rtol=0, atol=TOL)
        np.testing.assert_allclose(got[4:8], want.eta_dot[k], rtol=0, atol=TOL)
        np.testing.assert_allclose(got[8:12], want.eta_ddot[k], rtol=0, atol=TOL)
