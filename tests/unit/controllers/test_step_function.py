"""The compiled period (controllers/step_function.py) against the numpy path it mirrors.

Two stacks see the same measurements every period of a closed-loop flight: the one flying
(the numpy path: observer, dead-time predictor, adaptive law, reference sampling,
feed-forward) and a twin on the StepFunction that is told what the first one sent. Every
period the OCP parameters each hands its NMPC and the estimators' outputs must agree to
rounding, on the paper's flight, on a vehicle with dead time (the rollout inside the
Function), on a saturated flight (the adaptive law's anti-windup branches) and on a reference
with no symbolic form (waypoints: sampled in numpy, the rest compiled).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import FLIGHT_CONTROLLERS, ControllerKind, ControlStack
from offboard.experiment.runner import ClosedLoop, RunSettings
from tests.conftest import CONFIG

PARAMS = ("x0", "eta_ref", "mu_ff", "d", "mu_prev")
OUTPUTS = ("mu_adaptive", "d_hat_observer", "d_hat_adaptive", "xi_hat", "eta_ref")
# Both paths are exact; they differ by rounding: the dead-time rollout's order of operations in
# the parameters, and for the adaptive law's outputs the rounding its integrator carries over the
# flight. The commands differ by what the solver makes of that; each tolerance is orders of
# magnitude above the rounding and below any changed term.
TOL_PARAMS, TOL_ESTIMATES, TOL_MU = 1e-9, 1e-9, 1e-8


def _fly_twins(kind: str, vehicle_file: str, scenario_file: str, seconds: float, state_age_s: float = 0.0) -> dict:
    cfg = load_config(CONFIG / vehicle_file)
    cfg = replace(cfg, controller=replace(cfg.controller, solver="rti"))  # interpreted: no compile
    scenario = load_scenario(CONFIG / "scenarios" / scenario_file)
    loop = ClosedLoop(ControllerKind(kind), cfg, scenario, RunSettings(seconds))
    twin = ControlStack(ControllerKind(kind), cfg.vehicle, cfg.controller, scenario.reference, compiled_step=True)
    assert loop.stack.step_function is None and twin.step_function is not None
    seen: dict[str, object] = {}
    for stack, name in ((loop.stack, "numpy"), (twin, "compiled")):

        def tap(params, solve=stack.nmpc.step, name=name):
            seen[name] = params
            return solve(params)

        stack.nmpc.step = tap
    worst = dict.fromkeys(PARAMS + OUTPUTS + ("mu",), 0.0)
    flying = loop.stack.step

    def both(t, eta, nu):
        a = flying(t, eta, nu, state_age_s)
        b = twin.step(t, eta, nu, state_age_s)
        for f in PARAMS:
            worst[f] = max(worst[f], float(np.max(np.abs(getattr(seen["numpy"], f) - getattr(seen["compiled"], f)))))
        for f in OUTPUTS + ("mu",):
            diff = np.abs(np.asarray(getattr(a, f)) - np.asarray(getattr(b, f)))
            worst[f] = max(worst[f], float(np.max(diff, initial=0.0)))
        twin.notify_sent(a.mu)  # the twin believes the command that flew
        return a

    loop.stack.step = both
    while not loop.done:
        loop.step()
    return worst


def _check(worst: dict) -> None:
    for f in PARAMS:
        assert worst[f] < TOL_PARAMS, (f, worst[f])
    for f in OUTPUTS:
        assert worst[f] < TOL_ESTIMATES, (f, worst[f])
    assert worst["mu"] < TOL_MU, worst["mu"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", FLIGHT_CONTROLLERS)
def test_compiled_period_equals_numpy_on_the_paper_flight(kind):
    _check(_fly_twins(kind, "m100.toml", "paper.toml", 8.0))


@pytest.mark.slow
@pytest.mark.parametrize("scenario_file", ["saturation-paper-x1.5.toml", "waypoints.toml"])
def test_compiled_period_equals_numpy_saturated_and_with_a_numpy_reference(scenario_file):
    _check(_fly_twins("adaptive_mod", "m100.toml", scenario_file, 10.0))


@pytest.mark.slow
@pytest.mark.parametrize("state_age_s", [0.0, 0.045])
def test_compiled_period_equals_numpy_with_dead_time(state_age_s):
    """The rollout over the dead time, and (with an age) the plan's reference sampled apart
    from the measurement's own instant."""
    _check(_fly_twins("adaptive_mod", "vehicles/arducopter-like.toml", "paper.toml", 8.0, state_age_s))


def test_non_finite_measurement_falls_back_to_numpy_and_recovers():
    cfg = load_config(CONFIG / "m100.toml")
    cfg = replace(cfg, controller=replace(cfg.controller, solver="rti"))
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stacks = [
        ControlStack(ControllerKind.ADAPTIVE_MOD, cfg.vehicle, cfg.controller, scenario.reference, compiled_step=flag)
        for flag in (False, True)
    ]
    eta, nu = np.asarray(scenario.eta0, float), np.asarray(scenario.nu0, float)
    bad = eta.copy()
    bad[0] = np.nan
    dt = cfg.controller.dt
    for k, e in enumerate([eta, eta, bad, eta, eta]):
        out = [s.step(k * dt, e, nu + 0.01 * k) for s in stacks]
        assert out[0].fallback == out[1].fallback
        np.testing.assert_allclose(out[1].mu, out[0].mu, atol=TOL_MU)
        np.testing.assert_allclose(out[1].d_hat_observer, out[0].d_hat_observer, atol=TOL_ESTIMATES)


def test_compiled_period_reports_its_parts_for_the_bench():
    """`offboard bench` shows "prepare" (the one call) where the numpy path shows estimators and
    reference; the parts never exceed the step they are part of."""
    cfg = load_config(CONFIG / "m100.toml")
    cfg = replace(cfg, controller=replace(cfg.controller, solver="rti"))
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = ControlStack(
        ControllerKind.ADAPTIVE_MOD, cfg.vehicle, cfg.controller, scenario.reference, compiled_step=True
    )
    out = stack.step(0.0, np.asarray(scenario.eta0, float), np.asarray(scenario.nu0, float))
    parts = stack.parts_ms
    assert {"prepare", "nmpc", "limits", "qp_assembly", "qp_solve"} <= set(parts)
    assert "estimators" not in parts and "reference" not in parts
    assert sum(parts[k] for k in ("prepare", "nmpc", "limits")) <= out.compute_ms * 1.001
