"""The RTI at its bounds ends near IPOPT's converged plan.

Where the bounds bind, one SQP step per period is far from IPOPT's plan: Gauss-Newton needs
several steps there (the active set mostly unchanged: the plan at the bound is curved by the
yaw). The solver keeps stepping while the active-set iteration solves the QPs; only a QP that
needs HPIPM ends the period.

The problems are the QP tests' (tests/unit/controllers/test_rti_qp.py): a state at the
velocity bound, a reference that pushes on it, a rolled-out warm start; here the ones whose
first QP binds and is settled by the active-set iteration.
"""

from __future__ import annotations

import numpy as np

from offboard.controllers.solvers.ipopt import IpoptSolver
from offboard.controllers.solvers.rti import RtiSolver
from tests.unit.controllers.test_rti import paper_spec
from tests.unit.controllers.test_rti_qp import near_saturation

SEEDS = range(40)


def test_bound_active_solve_commands_what_ipopt_commands():
    spec = paper_spec()
    ipopt, one_step, rti = IpoptSolver(spec), RtiSolver(spec, max_sqp_iter=1), RtiSolver(spec)
    one_err, err, steps = [], [], []
    for seed in SEEDS:
        params, guess_x, guess_mu = near_saturation(spec, seed)
        before = dict(one_step.qp_stats)
        first = one_step.solve(params, guess_x.copy(), guess_mu.copy())
        if one_step.qp_stats["bounded"] == before["bounded"] or one_step.qp_stats["hpipm"] > before["hpipm"]:
            continue  # the first QP did not bind, or needed HPIPM (that period stays at one step)
        want = ipopt.solve(params, guess_x.copy(), guess_mu.copy())
        got = rti.solve(params, guess_x.copy(), guess_mu.copy())
        assert want.ok and got.ok and first.ok, (want.status, got.status, first.status)
        one_err.append(float(np.max(np.abs(first.mu[0] - want.mu[0]))))
        err.append(float(np.max(np.abs(got.mu[0] - want.mu[0]))))
        steps.append(got.iterations)
    print(
        f"{len(err)} problems; first command vs IPOPT: one step median {np.median(one_err):.3f}, "
        f"max {max(one_err):.3f}; solve median {np.median(err):.4f}, max {max(err):.3f}; steps {steps}"
    )
    assert len(err) >= 10  # enough of the problems bind and settle
    assert np.median(one_err) > 0.3  # one step is far off
    # up to four steps from these cold, rolled-out warm starts (many at the cap) close much of the
    # gap; in flight each period starts from the last plan and comes closer still (offboard bench
    # --saturated; the README's speed section)
    assert np.median(err) < 0.6 * np.median(one_err)
    assert min(steps) > 1
