"""Behaviour at the command bounds: the NMPC plans with the bound instead of holding,
the adaptive law does not wind up, the observer estimates from what was applied; and the
three smaller fixes: yaw-wrap warm start, the predictor's history while telemetry is stale,
the adaptive law's gate in body axes."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

from flightspec import load_scenario
from flightspec.autopilot import ResponseSpec
from flightspec.vehicle import M100_XI
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.controllers import ControllerKind, ControlStack
from offboard.controllers.nmpc import Fallback, Nmpc
from offboard.controllers.ocp import OcpParams
from offboard.controllers.solvers.rti import RtiSolver
from offboard.estimators import AdaptiveGains, AdaptiveLaw
from offboard.frames import wrap_pi
from tests.unit.controllers.test_rti import paper_spec

DT = 1 / 30


def test_disturbance_beyond_the_bound_is_planned_at_the_bound_not_held():
    """A held disturbance 1.5x what mu_max can reject: the vehicle will drift, and the plan says
    so: full command against it on every period, no fallback."""
    spec = paper_spec()
    mu_max = np.asarray(spec.mu_max)
    nmpc = Nmpc(spec, RtiSolver(spec))
    N, F = spec.horizon_steps, spec.discrete_dynamics()
    d = np.array([0.0, 1.5 * mu_max[1], 0.0, 0.0])
    x = np.array([0.0, 0.0, 5.0, 0.0, 0, 0, 0, 0])
    eta_ref = np.tile(x[:4], (N + 1, 1))
    for _ in range(60):  # 2 s: the drift builds up to ~4 m/s, close to nu_max
        out = nmpc.step(OcpParams(x, eta_ref, np.tile(-d, (N, 1)), np.tile(d, (N, 1)), np.zeros(4)))
        assert out.ok and out.fallback is Fallback.NONE, out.status
        assert out.mu[1] == pytest.approx(-mu_max[1], abs=1e-6)
        x = np.asarray(F(x, out.mu, d)).ravel()
    assert x[5] > 0.5  # it does drift: the problem really was beyond the bound


def test_yaw_wrap_warm_start_keeps_one_sqp_step_and_a_smooth_command():
    """Yaw measured wrapped to (-pi, pi] while the vehicle turns through pi."""
    spec = paper_spec()
    nmpc = Nmpc(spec, RtiSolver(spec))
    N, F = spec.horizon_steps, spec.discrete_dynamics()
    rate = 0.6  # rad/s
    x = np.array([0.0, 0.0, 5.0, np.pi - 40 * DT * rate, 0, 0, 0, rate])
    iters, mus, crossed = [], [], None
    for k in range(150):  # without feed-forward the NMPC settles at ~0.26 rad/s: the wrap comes at ~83
        measured = x.copy()
        measured[3] = wrap_pi(x[3])
        t = np.arange(N + 1) * DT
        psi_ref = measured[3] + rate * t  # unwrapped near the measured yaw, as the stack does
        eta_ref = np.column_stack([np.zeros(N + 1), np.zeros(N + 1), np.full(N + 1, 5.0), psi_ref])
        out = nmpc.step(OcpParams(measured, eta_ref, np.zeros((N, 4)), np.zeros((N, 4)), np.zeros(4)))
        assert out.ok, out.status
        iters.append(out.iterations)
        mus.append(out.mu)
        if crossed is None and measured[3] < 0:
            crossed = k
        x = np.asarray(F(x, out.mu, np.zeros(4))).ravel()
    assert crossed is not None and 20 < crossed < 130
    after = slice(10, None)  # past the cold start
    assert max(iters[after]) == 1, iters  # a warm start 2 pi off would take more steps at the wrap
    jumps = np.abs(np.diff(np.array(mus)[:, 3]))[10:]
    assert jumps.max() < 2e-3 * spec.mu_max[3], jumps.max()  # no transient at the wrap


def test_stale_periods_enter_the_dead_time_predictor_as_zero_commands():
    cfg = load_config()
    vehicle = dataclasses.replace(cfg.vehicle, response=ResponseSpec(dead_time_s=(0.2, 0.2, 0.2, 0.2)))
    hover = load_scenario(DEFAULT_CONFIG.parent / "scenarios" / "hover.toml")  # (0, 0, 5)
    stack = ControlStack(ControllerKind.NOMINAL, vehicle, cfg.controller, hover.reference)
    eta, nu = np.array([-1.0, 0.0, 5.0, 0.0]), np.zeros(4)
    for k in range(10):
        out = stack.step(k * DT, eta, nu)
    assert abs(out.mu[0]) > 0.1  # it commands towards the reference
    for k in range(10, 13):  # three stale periods: zero sent, no step
        stack.notify_sent(np.zeros(4), k * DT)
    stack.step(13 * DT, eta, nu)
    sent = list(stack.delay._sent)
    np.testing.assert_allclose(sent[-3:], 0.0)  # the three zeros, in order, one per period
    assert abs(sent[-4][0]) > 0.1  # and before them the last real command
    # what acts in 3 periods (sent 6 - 3 ago) is the first stale zero, as the vehicle will see
    assert stack.delay.delay_steps[0] == 6
    assert stack.delay.acting_input(3, None)[0] == 0.0


def test_engagement_gate_uses_body_axes():
    gains = AdaptiveGains(engage_error=(1.0, 3.0, 1.5, 3.2))
    law = AdaptiveLaw(M100_XI, (0, 0), gains, DT)
    # heading 90 deg (facing +y world), 2 m east error (world x) is 2 m to the right: lateral
    gate = law.engagement(np.array([0.0, 0.0, 5.0, np.pi / 2]), np.array([2.0, 0.0, 5.0, np.pi / 2]))
    assert gate[0] == pytest.approx(1.0)  # forward: no error
    assert gate[1] == pytest.approx((3.0 - 2.0) / 1.5)  # lateral: 2 m of its 3 m
    gate0 = law.engagement(np.array([0.0, 0.0, 5.0, 0.0]), np.array([2.0, 0.0, 5.0, 0.0]))
    assert gate0[0] == 0.0 and gate0[1] == 1.0  # at heading 0 the same error is forward


def _push(law, steps, unapplied):
    """A constant push the law answers with a positive bias (sigma > 0 on x)."""
    out = None
    for _ in range(steps):
        out = law.step(
            np.array([-0.3, 0, 5.0, 0]),
            np.array([-0.2, 0, 0, 0]),
            np.array([0.0, 0, 5.0, 0]),
            np.zeros(4),
            np.zeros(4),
            unapplied=unapplied(out),
        )
    return out


def test_adaptive_law_does_not_wind_up_against_a_clipped_correction():
    gains = AdaptiveGains(gamma_bias=(50.0,) * 4)
    free = AdaptiveLaw(M100_XI, (0, 0), gains, DT)
    out_free = _push(free, 150, lambda out: None)
    assert out_free.at_limit  # unclipped, a persistent push reaches the bound
    clipped = AdaptiveLaw(M100_XI, (0, 0), gains, DT)
    # the vehicle takes only 0.5 of the correction on x: the rest comes back as unapplied
    out = _push(clipped, 150, lambda out: None if out is None else np.array([max(out.mu_hat_u[0] - 0.5, 0.0), 0, 0, 0]))
    assert not out.at_limit
    assert out.mu_hat_u[0] < 1.0  # settles near what the vehicle can take
    assert clipped.xi_hat[8] < 0.3 * clipped.bounds[8]


def test_projection_lets_an_estimate_go_once_nothing_pushes_it_there():
    gains = AdaptiveGains(gamma_bias=(50.0,) * 4, bound_bias=3.0)
    law = AdaptiveLaw(M100_XI, (0, 0), gains, DT)
    _push(law, 150, lambda out: None)
    assert law.xi_hat[8] == pytest.approx(law.bounds[8])  # pushed hard: at the edge
    for _ in range(60):  # 2 s on the reference, nothing pushing: the estimate leaves the edge
        law.step(np.array([0.0, 0, 5.0, 0]), np.zeros(4), np.array([0.0, 0, 5.0, 0]), np.zeros(4), np.zeros(4))
    assert law.xi_hat[8] < (1 - 0.1) * law.bounds[8]
    assert law.xi_hat[8] > (1 - 0.25) * law.bounds[8]  # into the inner box, not back to zero


def test_observer_estimates_from_the_saturated_command():
    """mod under a constant lateral push 1.3x mu_max: the command sits at the bound, the observer
    (fed the command that was sent, not the one the NMPC wanted) still finds the true push."""
    from offboard.experiment.runner import ClosedLoop, RunSettings

    cfg = load_config()
    push = 1.3 * cfg.controller.mu_max[1]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "push.toml"
        path.write_text(f"""name = "push"
duration_s = 3.0
[initial]
eta = [0.0, 0.0, 5.0, 0.0]
[reference]
kind = "hover"
position_m = [0.0, 0.0, 5.0]
yaw_rad = 0.0
[disturbance]
y = [{{ kind = "constant", value = {push} }}]
""")
        scenario = load_scenario(path)
    loop = ClosedLoop(ControllerKind.MOD, cfg, scenario, RunSettings())
    while not loop.done:
        loop.step()
    rows = loop.trace.rows
    mu = np.array(rows["mu"])
    d_hat = np.array(rows["d_hat_observer"])
    assert all(f == "none" for f in rows["fallback"])
    assert np.mean(np.abs(mu[30:, 1]) >= cfg.controller.mu_max[1] - 1e-9) > 0.9  # saturated
    assert d_hat[-1, 1] == pytest.approx(push, rel=0.02)
