"""The RTI solver's bounded QP against IPOPT on the very same QP.

The QPs are the solver's own: its linearisation of the paper's OCP at states near the
velocity bound (0.95-0.98 of nu_max on one to three axes), with the reference either
behind (brake) or running away faster than nu_max (the bounds stop the chase), from a
rolled-out warm start. IPOPT solves each QP to 1e-12 with its bounds unrelaxed.

Both of the solver's bounded paths are held: the active-set iteration (the QPs with the
input bounds binding) and HPIPM (those where the velocity bounds make the iteration give up).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from offboard.controllers.ocp import OcpParams
from offboard.controllers.solvers.rti import KKT_PRIMAL, RtiSolver
from tests.unit.controllers.test_rti import paper_spec

N_QPS = 100


def near_saturation(spec, seed: int):
    """(params, guess_x, guess_mu): a state at the velocity bound, a reference that pushes on it."""
    rng = np.random.default_rng(seed)
    N, dt = spec.horizon_steps, spec.dt
    nu_max, mu_max = np.asarray(spec.nu_max), np.asarray(spec.mu_max)
    F = spec.discrete_dynamics()
    nu0 = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3, 1)])
    axes = rng.choice(3, size=rng.integers(1, 4), replace=False)
    nu0[axes] = rng.choice([-1.0, 1.0], len(axes)) * rng.uniform(0.95, 0.98, len(axes)) * nu_max[axes]
    eta0 = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-np.pi, np.pi, 1)])
    c, s = np.cos(eta0[3]), np.sin(eta0[3])
    v_world = np.array([c * nu0[0] - s * nu0[1], s * nu0[0] + c * nu0[1], nu0[2], nu0[3]])
    t = np.arange(N + 1)[:, None] * dt
    if rng.uniform() < 0.5:
        eta_ref = np.tile(eta0 - rng.uniform(0.3, 1.0) * v_world, (N + 1, 1))  # behind: brake
    else:
        eta_ref = eta0 + rng.uniform(0.2, 1.0) * v_world + 1.3 * v_world * t  # ahead, faster than nu_max
    d = np.tile(rng.uniform(-0.5, 0.5, 4), (N, 1))
    u = rng.uniform(-0.5, 0.5, 4) * mu_max
    x = [np.concatenate([eta0, nu0])]
    for k in range(N):
        x.append(np.asarray(F(x[-1], u, d[k])).ravel())
    guess_x = np.array(x)
    guess_x[1:, 4:] = np.clip(guess_x[1:, 4:], -nu_max, nu_max)
    params = OcpParams(x[0], eta_ref, np.tile(rng.uniform(-1, 1, 4), (N, 1)), d, rng.uniform(-1, 1, 4) * mu_max)
    return params, guess_x, np.tile(u, (N, 1))


def test_bounded_qps_match_ipopt_on_the_same_qp():
    spec = paper_spec()
    solver = RtiSolver(spec, max_sqp_iter=1)
    reference = ca.conic(
        "ipopt_qp",
        "nlpsol",
        {"h": solver.qp.hpipm.Hq_sp, "a": solver.qp.A_sp},
        {
            "nlpsol": "ipopt",
            "error_on_fail": False,
            "nlpsol_options": {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": 1e-12,
                "ipopt.bound_relax_factor": 0.0,
                "ipopt.max_iter": 500,
            },
        },
    )
    qp = solver.qp
    worst, active_counts, hpipm_ms, by_active_set = 0.0, [], [], 0
    for seed in range(N_QPS):
        params, guess_x, guess_mu = near_saturation(spec, seed)
        before = dict(solver.qp_stats)
        sol = solver.solve(params, guess_x, guess_mu)
        assert sol.ok, sol.status
        assert solver.qp_stats["relaxed"] == before["relaxed"], sol.status  # feasible with every bound
        if solver.qp_stats["bounded"] == before["bounded"]:
            continue  # the unbounded step met every bound: nothing bound
        step = qp.dw.copy()
        hpipm_ms.append(solver.parts_ms["qp_solve"])
        by_active_set += solver.qp_stats["hpipm"] == before["hpipm"]
        h = ca.project(ca.DM(qp.H_sp, qp.H) + KKT_PRIMAL * ca.DM.eye(solver.layout.n), qp.hpipm.Hq_sp)
        ref = reference(
            h=h,
            g=qp.g,
            a=ca.DM(qp.A_sp, qp.A),
            lba=-qp.c,
            uba=-qp.c,
            lbx=qp.lo,
            ubx=qp.hi,
        )
        assert reference.stats()["success"], reference.stats()["return_status"]
        ref_step = np.asarray(ref["x"]).ravel()
        worst = max(worst, float(np.max(np.abs(step - ref_step))))
        active_counts.append(
            int(np.sum(np.isclose(step, qp.lo, atol=1e-9, rtol=0) | np.isclose(step, qp.hi, atol=1e-9, rtol=0)))
        )
    assert len(active_counts) >= 0.5 * N_QPS  # most of them really are bound-active
    assert min(active_counts) >= 1
    assert worst < 1e-6, worst  # the QP's solution, not an approximation of it
    assert 15 <= by_active_set < len(active_counts), by_active_set  # both paths ran
    assert np.median(hpipm_ms) < 10.0  # the period's QP solves: a loose ceiling


@pytest.mark.parametrize("seed", [4, 11])
def test_bounded_step_meets_the_linearised_dynamics_exactly(seed):
    spec = paper_spec()
    solver = RtiSolver(spec, max_sqp_iter=1)
    params, guess_x, guess_mu = near_saturation(spec, seed)
    assert solver.solve(params, guess_x, guess_mu).ok
    assert solver.qp_stats["bounded"] == 1
    gap = np.asarray(ca.mtimes(ca.DM(solver.qp.A_sp, solver.qp.A), solver.qp.dw)).ravel() + solver.qp.c
    # no dynamics broken at the bounds: seed 4 goes to HPIPM, seed 11 to the active set (after its
    # proximal step on the multipliers)
    assert np.max(np.abs(gap)) < 5e-9
    assert np.all(solver.qp.dw <= solver.qp.hi) and np.all(solver.qp.dw >= solver.qp.lo)
