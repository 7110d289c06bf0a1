"""The QP of one RTI step: its data arrays and the cascade of solves that answers it.

Bounds rarely bind, so the step without bounds (one sparse LDL' of the KKT matrix,
compiled) comes first. When that step leaves a bound, the active-set iteration
(`rti_active_set.py`) solves the bounded QP with the same compiled LDL'; where it does not
settle, HPIPM (`rti_hpipm.py`) does. A period whose last bounded QP settled starts from
those sets, shifted, instead of the unbounded step.

Only the input bounds are hard. The velocity bounds (eq. 11d) can make a QP infeasible
when the vehicle already moves faster than nu_max or a disturbance pushes it beyond what
mu_max can hold: the QP is then solved again with the input bounds only, and the status
says "state bounds relaxed" (counted in `stats`), instead of failing to hold.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from offboard.controllers.solvers.rti_active_set import ActiveSetQp
from offboard.controllers.solvers.rti_functions import bind, gap_function
from offboard.controllers.solvers.rti_hpipm import HpipmQp
from offboard.controllers.solvers.rti_layout import RtiLayout


class RtiQp:
    """The QP data H, g, A, c (written in place by the linearisation; patterns H_sp, A_sp of
    `lin`), and its step dw, solved by `step` within lo <= dw <= hi.

    kkt: the unbounded KKT solve (`rti_functions.kkt_solve`); kkt_fixed: the one with fixed
    steps (`rti_functions.kkt_fixed_solve`), either compiled or not. stats counts QPs solved
    with their bounds ("bounded"), active-set iterations, HPIPM solves and iterations, and
    solves with the state bounds relaxed."""

    def __init__(self, layout: RtiLayout, lin: ca.Function, kkt: ca.Function, kkt_fixed: ca.Function, step_tol: float):
        H_sp, A_sp = lin.sparsity_out(0), lin.sparsity_out(2)
        self.H_sp, self.A_sp = H_sp, A_sp
        n, m = layout.n, A_sp.size1()
        self._lb, self._ub, self._state_bounded = layout.lb, layout.ub, layout.state_bounded
        self.stats = {"bounded": 0, "hpipm_iter": 0, "relaxed": 0, "active_set_iter": 0, "hpipm": 0}
        # zero-copy evaluation: the Functions read and write these arrays in place
        self.H, self.g = np.zeros(H_sp.nnz()), np.zeros(n)
        self.A, self.c = np.zeros(A_sp.nnz()), np.zeros(m)
        self.dw = np.zeros(n)
        self.lo, self.hi = np.zeros(n), np.zeros(n)  # bounds of the step dw
        data = (self.H, self.g, self.A, self.c)
        gap_fn = gap_function(A_sp)
        self.hpipm = HpipmQp(layout, H_sp, A_sp, gap_fn, data, self.stats)
        self.active_set = ActiveSetQp(layout, kkt_fixed, gap_fn, data, self.stats, step_tol)
        self._kkt_fn = kkt  # keep the Function alive while its buffer is used
        self._kkt_buf, self._kkt_eval = bind(kkt, data, (self.dw,))

    def start_period(self) -> None:
        """A new period's plan (the last one shifted): shift the active-set warm start too."""
        self.active_set.shift_warm_start()

    def step(self, w: np.ndarray, step_follows: bool) -> tuple[bool, str]:
        """Solve the QP linearised at w into self.dw; (ok, status note). step_follows: whether
        another SQP step may follow this one (a large step is then not the period's last)."""
        self.active_set.step_follows = step_follows
        ok, note = self._solve(w)
        self.active_set.guess = self.active_set.settled  # the next SQP step's QP: the same plan
        return ok, note

    def _solve(self, w: np.ndarray) -> tuple[bool, str]:
        lo, hi = self.lo, self.hi
        np.subtract(self._lb, w, out=lo)
        np.subtract(self._ub, w, out=hi)
        active = self.active_set
        guess, active.settled = active.guess, None
        if guess is not None and active.solve(lo, hi, *guess, self.dw):
            # bounds were active in the last QP: its sets are the first guess (no unbounded step)
            if active.fixed.any():
                self.stats["bounded"] += 1
            else:
                active.settled = None
            return True, ""
        self._kkt_eval()
        dw = self.dw
        if (dw <= hi).all() and (dw >= lo).all():
            return True, ""
        self.stats["bounded"] += 1
        active.reset_multipliers()
        if active.solve(lo, hi, dw > hi, dw < lo, dw):
            return True, ""
        active.settled = None
        self.stats["hpipm"] += 1
        self.hpipm.load()
        ok, why = self.hpipm.solve(lo, hi, dw)
        if ok:
            return True, ""
        # only the input bounds are hard: without the velocity bounds the QP is always feasible
        self.stats["relaxed"] += 1
        relaxed = self._state_bounded
        ok, why2 = self.hpipm.solve(np.where(relaxed, -np.inf, lo), np.where(relaxed, np.inf, hi), dw)
        if ok:
            return True, f"state bounds relaxed ({why})"
        return False, f"bounded QP failed: {why}; with the input bounds only: {why2}"
