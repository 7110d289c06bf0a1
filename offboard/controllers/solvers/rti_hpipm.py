"""The RTI's bounded QP by HPIPM, for the QPs the active-set iteration does not settle.

HPIPM is a structured interior-point method (one Riccati recursion per iteration), called
through CasADi's conic interface given the stage structure of `rti_layout.py`. It is called
as it is (it is compiled already). Its answer is checked (finite, linearised dynamics,
bounds) before use.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU
from offboard.controllers.solvers.rti_functions import GAP_TOL, KKT_PRIMAL, bind
from offboard.controllers.solvers.rti_layout import RtiLayout

# "speed" mode, residual tolerances well below what a command needs. INF stands for a missing
# bound (the eta states): a finite stand-in far outside any step keeps its complementarity
# term harmless.
HPIPM_OPTIONS = {
    "mode": "speed",
    "iter_max": 30,
    "res_g_max": 1e-9,
    "res_b_max": 1e-9,
    "res_d_max": 1e-9,
    "res_m_max": 1e-9,
}
HPIPM_INF = 1e4
# How far a checked step may leave its bounds (absolute).
BOUND_TOL = 1e-6


class HpipmQp:
    """HPIPM on the QP data arrays (H, g, A, c) it is given, with the unbounded step's H
    pattern (H_sp) and A's (A_sp).

    HPIPM reads H + KKT_PRIMAL I (the same QP as the LDL' steps'), g, A, -c (both sides of the
    dynamics) and the step's bounds, cold-started. gap_fn: the dynamics gap
    (`rti_functions.gap_function`); qp_stats: the solver's counters, of which this adds
    "hpipm_iter". last_stats: HPIPM's statistics of its last solve."""

    def __init__(self, layout: RtiLayout, H_sp: ca.Sparsity, A_sp: ca.Sparsity, gap_fn, data: tuple, qp_stats: dict):
        N, nz, n = layout.N, layout.nz, layout.n
        m = A_sp.size1()
        self._H, self._g, self._A, self._c = data
        self._stats = qp_stats
        # H + KKT_PRIMAL I: its pattern has the full diagonal, the same A
        self.Hq_sp = H_sp + ca.Sparsity.diag(n)
        self._diag = np.asarray(ca.DM(ca.project(ca.DM.eye(n), self.Hq_sp)).nonzeros()) * KKT_PRIMAL
        slot = (
            np.asarray(ca.project(ca.DM(H_sp, np.arange(1, H_sp.nnz() + 1)), self.Hq_sp).nonzeros(), int) - 1
        )  # each Hq entry's slot in H, or -1
        self._hq_at, self._hq_from = np.flatnonzero(slot >= 0), slot[slot >= 0]
        self._Hq = np.zeros(self.Hq_sp.nnz())
        self._hpipm = ca.conic(
            "rti_qp",
            "hpipm",
            {"h": self.Hq_sp, "a": A_sp},
            {
                "N": N,
                "nx": [0] + [nz] * N,
                "nu": [NU] * N + [0],
                "ng": [0] * (N + 1),
                "inf": HPIPM_INF,
                "hpipm": dict(HPIPM_OPTIONS),
                "error_on_fail": False,
            },
        )
        self._fns = (self._hpipm, gap_fn)  # keep the Functions alive while their buffers are used
        self._neg_c, self._lo, self._hi, self._x = np.zeros(m), np.zeros(n), np.zeros(n), np.zeros(n)
        self._args = (
            self._Hq,
            self._g,
            self._A,
            self._neg_c,
            self._neg_c,
            self._lo,
            self._hi,
            np.zeros(n),
            np.zeros(n),
            np.zeros(m),
        )
        self._res = (self._x, np.zeros(1), np.zeros(m), np.zeros(n))
        self._gap = np.zeros(1)
        self._gap_buf, self._gap_eval = bind(gap_fn, (self._A, self._c, self._x), (self._gap,))
        self.last_stats: dict = {}

    def load(self) -> None:
        """Take up the current QP data (H + KKT_PRIMAL I, -c) for the solves that follow."""
        Hq = self._Hq
        np.copyto(Hq, self._diag)
        Hq[self._hq_at] += self._H[self._hq_from]
        np.negative(self._c, out=self._neg_c)

    def solve(self, lo: np.ndarray, hi: np.ndarray, dw: np.ndarray) -> tuple[bool, str]:
        """The loaded QP with bounds lo <= step <= hi into dw, checked; (ok, why not).

        Each solve binds a fresh buffer to the arrays: a buffer evaluated a second time
        returned steps that break the linearised dynamics (CasADi 3.8: its memory keeps
        state of the first solve), and a fresh buffer is still cheaper than a plain call."""
        self._lo[:], self._hi[:] = lo, hi
        buf, evaluate = bind(self._hpipm, self._args, self._res)
        evaluate()
        step = self._x
        stats = self.last_stats = buf.stats()
        self._stats["hpipm_iter"] += int(stats.get("iter_count", 0))
        if not np.all(np.isfinite(step)):
            return False, f"non-finite step (hpipm status {stats.get('return_status')})"
        self._gap_eval()
        gap = self._gap[0]
        excess = max(np.max(step - hi), np.max(lo - step))
        if gap > GAP_TOL or excess > BOUND_TOL:
            return False, (
                f"hpipm status {stats.get('return_status')}: dynamics gap {gap:.2g}, bound excess {excess:.2g}"
            )
        np.clip(step, lo, hi, out=dw)
        return True, ""
