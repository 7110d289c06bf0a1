"""Real-time iteration: Gauss-Newton SQP steps per period on the paper's OCP (one to four).

The same multiple-shooting problem as `IpoptSolver` (same cost, same RK4 step, same
yaw wrap, same bounds), linearised at the warm start (the shifted previous plan) and
solved as one QP per SQP step (Diehl's real-time iteration), instead of IPOPT to
convergence. `RtiSolver` composes the parts:

rti_layout.py      where variables and parameters sit in w and p; the bounds; warm-start packing
rti_functions.py   the CasADi Functions: Gauss-Newton linearisation, KKT solves, dynamics gap
rti_qp.py          one step's QP: the unbounded LDL' step, then the bounded solves, relaxation
rti_active_set.py  the bounded QP by a primal-dual active-set iteration, and its warm start
rti_hpipm.py       the bounded QP by HPIPM where the active-set iteration does not settle

Both bounded answers are checked (linearised dynamics, bounds, finiteness) before use, and
tested against IPOPT on the same QPs (tests/unit/controllers/test_rti_qp.py).

Calls go through CasADi function buffers (numpy arrays read and written in place): a plain
call converts every argument and costs more than the computation. With `jit=True` the
linearisation and LDL' steps are compiled to C once and cached (see `codegen.py`).
"""

from __future__ import annotations

import time

import numpy as np

from offboard.controllers.ocp import OcpParams, OcpSolution, OcpSpec
from offboard.controllers.solvers.rti_functions import (
    KKT_DUAL,
    KKT_PRIMAL,
    bind,
    kkt_fixed_solve,
    kkt_solve,
    linearisation,
    linearisation_whole,
)
from offboard.controllers.solvers.rti_layout import RtiLayout
from offboard.controllers.solvers.rti_qp import RtiQp

__all__ = ["KKT_DUAL", "KKT_PRIMAL", "RtiSolver"]


class RtiSolver:
    """Gauss-Newton RTI: each step's QP by sparse LDL', or by an active-set iteration or
    HPIPM when a bound binds.

    max_sqp_iter: SQP steps per solve at most. One is Diehl's real-time iteration: after a
    fast change, or where the command bounds bind (the plan at the bound is curved by the
    yaw and the velocity bounds), one Gauss-Newton step from the shifted plan is not yet
    converged and tracks worse than IPOPT. A few more, stopping once the plan's inputs move
    by less than step_tol, track as IPOPT does (README, Benchmarks; docs/derivation.md
    section 7).
    step_tol: stop iterating when the largest change of a planned input falls below it
    (rad/s or m/s of command).
    max_hpipm_sqp_iter: SQP steps at most once a step's QP needed HPIPM, the slowest of the
    QP solves: 1 keeps such a period at one HPIPM solve, the real-time iteration proper; QPs
    the active-set iteration settles count as any other step.
    jit: compile the linearisation and the KKT solves to C (cached in cache_dir, else
    `codegen.cache_root()`; see `build_info`).

    qp_stats counts the QP solves (see `RtiQp`); parts_ms is the last solve's time in the
    linearisation ("qp_assembly") and the QP solves ("qp_solve")."""

    name = "rti"

    def __init__(
        self,
        spec: OcpSpec,
        max_sqp_iter: int = 4,
        step_tol: float = 0.03,
        jit: bool = False,
        cache_dir=None,
        max_hpipm_sqp_iter: int = 1,
    ):
        if max_sqp_iter < 1:
            raise ValueError("max_sqp_iter must be >= 1")
        self.spec = spec
        self.max_sqp_iter = max_sqp_iter
        self.max_hpipm_sqp_iter = max_hpipm_sqp_iter
        layout = self.layout = RtiLayout(spec)
        started = time.perf_counter()
        # compiled: the staged form (small code); interpreted: the whole-horizon SX expression,
        # which CasADi's SX machine runs faster than the MX map (the same values, tested)
        lin = linearisation(spec, layout) if jit else linearisation_whole(spec, layout)
        kkt = kkt_solve(lin)
        kkt_fixed = kkt_fixed_solve(lin)
        self.build_info = {"jit": jit, "cached": None, "compile_s": 0.0, "library": None}
        if jit:
            from offboard.controllers.solvers.codegen import compiled

            (lin_c, kkt, kkt_fixed), info = compiled([lin, kkt, kkt_fixed], "rti_nmpc", cache_dir=cache_dir)
            self.build_info.update(info)
        else:
            lin_c = lin
        self._fns = (lin_c, kkt, kkt_fixed)  # keep the Functions alive while their buffers are used
        qp = self.qp = RtiQp(layout, lin, kkt, kkt_fixed, step_tol)
        self.build_info["build_s"] = round(time.perf_counter() - started, 3)

        # zero-copy evaluation: the linearisation reads w, p and writes the QP data in place
        self._w, self._p = np.zeros(layout.n), np.zeros(lin.nnz_in(1))
        self._lin_buf, self._lin_eval = bind(lin_c, (self._w, self._p), (qp.H, qp.g, qp.A, qp.c))
        self._dw_u = layout.input_steps(qp.dw)  # a view: the steps of the inputs
        self.qp_stats = qp.stats
        self.parts_ms: dict[str, float] = {}  # last solve: linearisation (QP data) and QP solves

    @property
    def step_tol(self) -> float:
        return self.qp.active_set.step_tol

    @step_tol.setter
    def step_tol(self, value: float) -> None:
        self.qp.active_set.step_tol = value

    @property
    def hpipm_stats(self) -> dict:
        """HPIPM's statistics of its last solve ({} before the first)."""
        return self.qp.hpipm.last_stats

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        start = time.perf_counter()
        layout, qp = self.layout, self.qp
        layout.pack_params(self._p, params)
        layout.pack_plan(self._w, guess_x, guess_mu, params.mu_prev)
        qp.start_period()  # the last period's bounds, one stage on
        w, dw = self._w, qp.dw
        ok, status, sqp, notes = True, "", 0, ""
        hpipm_before = self.qp_stats["hpipm"]
        clock = time.perf_counter
        t_lin = t_qp = 0.0
        for sqp in range(1, self.max_sqp_iter + 1):
            t0 = clock()
            self._lin_eval()
            t1 = clock()
            ok, status = qp.step(w, step_follows=sqp < self.max_sqp_iter)
            t_lin, t_qp = t_lin + t1 - t0, t_qp + clock() - t1
            if ok and status:
                notes = status
            if ok and not np.isfinite(dw).all():
                ok, status = False, "non-finite step"
            if not ok:
                break
            w += dw
            if np.abs(self._dw_u).max() < self.step_tol:
                break
            if self.qp_stats["hpipm"] > hpipm_before and sqp >= self.max_hpipm_sqp_iter:
                break
        mu, x = layout.plan(w, params.x0)
        if ok:
            status = "Solve_Succeeded" + (f" ({sqp} SQP steps)" if sqp > 1 else "") + (f"; {notes}" if notes else "")
        self.parts_ms = {"qp_assembly": t_lin * 1e3, "qp_solve": t_qp * 1e3}
        return OcpSolution(mu, x, ok, status, sqp, time.perf_counter() - start)
