"""The real-time-iteration backend against IPOPT on the same OCP, its bounds, its build cache,
and the NMPC fallback with both backends."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from offboard.config import load_config
from offboard.controllers.nmpc import Fallback, Nmpc
from offboard.controllers.ocp import OcpParams, OcpSpec
from offboard.controllers.solvers import make_solver
from offboard.controllers.solvers.ipopt import IpoptSolver
from offboard.controllers.solvers.rti import RtiSolver
from offboard.controllers.solvers.rti_functions import linearisation, linearisation_whole
from offboard.controllers.solvers.rti_layout import RtiLayout


def paper_spec(**changes) -> OcpSpec:
    cfg = load_config()
    c, v = cfg.controller, cfg.vehicle
    spec = OcpSpec(
        xi=v.xi,
        offset_ab=v.offset_m[:2],
        horizon_steps=c.horizon_steps,
        dt=c.dt,
        Q=c.Q,
        R=c.R,
        R_rate=c.R_rate,
        mu_max=c.mu_max,
        nu_max=c.nu_max,
    )
    return dataclasses.replace(spec, **changes)


def random_problem(spec: OcpSpec, seed: int) -> OcpParams:
    """A state near hover and a moving reference a few metres away, with a held disturbance."""
    rng = np.random.default_rng(seed)
    N = spec.horizon_steps
    x0 = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.8, 0.8, 4)])
    start = x0[:4] + np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 1)])
    velocity = rng.uniform(-1, 1, 4) * np.array([1.0, 1.0, 0.5, 0.3])
    eta_ref = start + np.outer(np.arange(N + 1) * spec.dt, velocity)
    mu_ff = np.tile(rng.uniform(-0.5, 0.5, 4), (N, 1))
    d = np.tile(rng.uniform(-0.5, 0.5, 4), (N, 1))
    return OcpParams(x0, eta_ref, mu_ff, d, rng.uniform(-0.5, 0.5, 4))


def cold_guess(spec: OcpSpec, params: OcpParams):
    N = spec.horizon_steps
    return np.tile(params.x0, (N + 1, 1)), np.zeros((N, 4))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iterated_rti_solves_the_same_ocp_as_ipopt(seed):
    spec = paper_spec()
    params = random_problem(spec, seed)
    ref = IpoptSolver(spec).solve(params, *cold_guess(spec, params))
    got = RtiSolver(spec, max_sqp_iter=40, step_tol=1e-10).solve(params, *cold_guess(spec, params))
    assert ref.ok and got.ok
    # IPOPT stops at tol 1e-6 and the KKT solve carries a 1e-4 proximal / 1e-7 dual regularisation:
    # inputs agree to ~1e-5
    np.testing.assert_allclose(got.mu[0], ref.mu[0], atol=1e-4)
    np.testing.assert_allclose(got.x, ref.x, atol=1e-3)


def test_one_rti_step_at_the_ipopt_solution_stays_there():
    spec = paper_spec()
    params = random_problem(spec, 7)
    ref = IpoptSolver(spec).solve(params, *cold_guess(spec, params))
    got = RtiSolver(spec).solve(params, ref.x, ref.mu)
    assert got.ok and got.iterations == 1
    np.testing.assert_allclose(got.mu, ref.mu, atol=1e-4)  # a converged point is a fixed point of the step


def test_rate_penalty_uses_the_augmented_state_and_matches_ipopt():
    spec = paper_spec(R_rate=(0.5, 0.5, 0.5, 0.5))
    params = random_problem(spec, 3)
    ref = IpoptSolver(spec).solve(params, *cold_guess(spec, params))
    got = RtiSolver(spec, max_sqp_iter=40, step_tol=1e-10).solve(params, *cold_guess(spec, params))
    assert ref.ok and got.ok
    np.testing.assert_allclose(got.mu[0], ref.mu[0], atol=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_rti_respects_tight_bounds_on_mu_and_nu(seed):
    mu_max, nu_max = np.array([0.5, 0.5, 0.5, 0.3]), np.array([1.0, 1.0, 1.0, 0.5])
    spec = paper_spec(mu_max=tuple(mu_max), nu_max=tuple(nu_max))
    # no held disturbance: with |d| up to 0.5 against |mu| <= 0.3 the problem would be infeasible
    params = dataclasses.replace(random_problem(spec, seed), d=np.zeros((spec.horizon_steps, 4)))
    params.x0[4:] = np.clip(params.x0[4:], -0.9 * nu_max, 0.9 * nu_max)
    solver = RtiSolver(spec, max_sqp_iter=1)
    guess = cold_guess(spec, params)
    for _ in range(5):  # a few periods, warm-started like the NMPC does
        sol = solver.solve(params, *guess)
        assert sol.ok, sol.status
        assert np.all(np.abs(sol.mu) <= mu_max + 1e-12)
        assert np.all(np.abs(sol.x[1:, 4:]) <= nu_max + 1e-6)  # a bound is held by a 1e8 penalty
        guess = (sol.x, sol.mu)
    assert solver.qp_stats["bounded"] > 0  # the bounded path really ran
    assert solver.qp_stats["relaxed"] == 0  # and these QPs are feasible with every bound


@pytest.mark.parametrize("name", ["ipopt", "rti"])
def test_nan_state_falls_back_shifted_then_hold(name):
    spec = paper_spec()
    nmpc = Nmpc(spec, make_solver(name, spec))
    params = random_problem(spec, 4)
    first = nmpc.step(params)
    assert first.ok and first.fallback is Fallback.NONE
    bad = dataclasses.replace(params, x0=np.where(np.arange(8) == 0, np.nan, params.x0))
    out1, out2 = nmpc.step(bad), nmpc.step(bad)
    assert (out1.fallback, out2.fallback) == (Fallback.SHIFTED, Fallback.HOLD)
    assert not out1.ok and not out2.ok
    np.testing.assert_allclose(out2.mu, 0.0)
    assert np.all(np.isfinite(out1.mu))


@pytest.mark.parametrize("name", ["ipopt", "rti"])
def test_infeasible_state_bounds_are_relaxed_not_held(name):
    spec = paper_spec()
    nmpc = Nmpc(spec, make_solver(name, spec))
    params = random_problem(spec, 5)
    assert nmpc.step(params).ok
    # 3x the velocity bound: no bounded command brings nu back under nu_max in one period,
    # so the plan keeps the input bounds only, brakes, and says so
    nu = 3.0 * np.asarray(spec.nu_max) * np.array([1.0, -1.0, 1.0, 0.2])
    fast = dataclasses.replace(params, x0=np.concatenate([params.x0[:4], nu]))
    out = nmpc.step(fast)
    assert out.ok and out.fallback is Fallback.NONE, out.status
    assert "state bounds relaxed" in out.status
    assert np.all(np.abs(out.mu) <= np.asarray(spec.mu_max) + 1e-9)
    assert np.all(out.mu[:3] * nu[:3] < 0)  # braking on x, y, z
    assert np.any(np.abs(out.mu) >= np.asarray(spec.mu_max) - 1e-6)  # at the bound on some axis


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="needs a C compiler")
def test_jit_build_is_cached_and_gives_the_same_step(tmp_path):
    spec = paper_spec(horizon_steps=4)  # a short horizon compiles in seconds
    params = random_problem(spec, 6)
    first = RtiSolver(spec, jit=True, cache_dir=tmp_path)
    assert first.build_info["cached"] is False and first.build_info["compile_s"] > 0
    second = RtiSolver(spec, jit=True, cache_dir=tmp_path)
    assert second.build_info["cached"] is True and second.build_info["compile_s"] == 0.0
    assert second.build_info["library"] == first.build_info["library"]
    plain = RtiSolver(spec).solve(params, *cold_guess(spec, params))
    compiled = second.solve(params, *cold_guess(spec, params))
    np.testing.assert_allclose(compiled.mu, plain.mu, atol=1e-12)  # the same arithmetic, compiled
    other = RtiSolver(paper_spec(horizon_steps=4, Q=(2.0, 2.0, 2.0, 2.0)), jit=True, cache_dir=tmp_path)
    assert other.build_info["key"] != first.build_info["key"]  # another problem, another library


@pytest.mark.parametrize("R_rate", [None, (0.0,) * 4])
def test_staged_linearisation_equals_the_whole_horizon_expression(R_rate):
    """The looped stage Function (what runs) against one symbolic expression over the horizon,
    with and without the rate penalty's augmented state: same patterns, same values."""
    spec = paper_spec() if R_rate is None else paper_spec(R_rate=R_rate)
    layout = RtiLayout(spec)
    staged, whole = linearisation(spec, layout), linearisation_whole(spec, layout)
    rng = np.random.default_rng(5)
    for _ in range(3):
        w, p = rng.normal(size=staged.nnz_in(0)), rng.normal(size=staged.nnz_in(1))
        for i, (a, b) in enumerate(zip(staged(w, p), whole(w, p))):
            assert staged.sparsity_out(i) == whole.sparsity_out(i)
            # the same operations in the same order per stage: rounding only
            np.testing.assert_allclose(np.asarray(a.nonzeros()), np.asarray(b.nonzeros()), rtol=0, atol=1e-12)
