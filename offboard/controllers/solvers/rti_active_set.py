"""The RTI's bounded QP by a primal-dual active-set iteration, and its warm start.

Hintermueller, Ito and Kunisch's semismooth Newton on box bounds: the steps guessed at a
bound are fixed there and the rest solved for with the compiled KKT solve (the fixed ones
eliminated in place); then a fixed step whose multiplier pulls it inside is freed and a free
one beyond its bound fixed, until the sets repeat. Settled sets satisfy the QP's KKT
conditions, so the answer is the QP's solution, not a heuristic. Where the sets do not settle
(velocity bounds that over-determine the dynamics) the iteration gives up and HPIPM takes the
QP (`rti_hpipm.py`).

The settled sets and multipliers are kept: shifted one stage, they are the next period's
first guess (the warm start shifts the plan so), and unshifted the next SQP step's.
"""

from __future__ import annotations

import numpy as np

from offboard.controllers.solvers.rti_functions import GAP_TOL, bind
from offboard.controllers.solvers.rti_layout import RtiLayout

# Iterations on a bounded QP before HPIPM takes it; the sets usually repeat within a few.
ACTIVE_SET_MAX_ITER = 8
# Settled sets are solved once more from their own multipliers until the dynamics gap is below
# this: a tighter target than GAP_TOL, as exact as HPIPM's answers.
ACTIVE_SET_GAP_TOL = 1e-8
# A bound multiplier beyond this means the fixed steps leave the dynamics no solution (the
# dual regularisation then answers with multipliers of the order of 1/KKT_DUAL): it gives up.
ACTIVE_SET_MAX_MULTIPLIER = 1e5


class ActiveSetQp:
    """The active-set iteration over the QP data arrays (H, g, A, c) it is given.

    kkt_fixed: the KKT solve with fixed steps (`rti_functions.kkt_fixed_solve`); gap_fn: the
    dynamics gap (`rti_functions.gap_function`); data: the (H, g, A, c) arrays; qp_stats: the
    solver's counters, of which this adds "active_set_iter". step_tol: the SQP's stopping
    step (rad/s or m/s of command); step_follows: set by the caller when another SQP step may
    follow this QP's (see `solve`)."""

    def __init__(self, layout: RtiLayout, kkt_fixed, gap_fn, data: tuple, qp_stats: dict, step_tol: float):
        n, m = layout.n, data[3].size
        self._layout = layout
        self._stats = qp_stats
        self.step_tol = step_tol
        self.fixed, self._fixed_at = np.zeros(n), np.zeros(n)  # which steps are fixed, and where
        self._x, self._z = np.zeros(n), np.zeros(n)
        self._x_u = layout.input_steps(self._x)  # a view: its steps of the inputs
        self.step_follows = False  # this QP's step is not the period's last if it is large
        self._lam0, self._lam = np.zeros(m), np.zeros(m)
        self._fns = (kkt_fixed, gap_fn)  # keep the Functions alive while their buffers are used
        self._fixed_buf, self._fixed_eval = bind(
            kkt_fixed, (*data, self.fixed, self._fixed_at, self._lam0), (self._x, self._z, self._lam)
        )
        A, c = data[2], data[3]
        self._gap = np.zeros(1)
        self._gap_buf, self._gap_eval = bind(gap_fn, (A, c, self._x), (self._gap,))
        self.settled: tuple[np.ndarray, np.ndarray] | None = None  # the last bounded QP's sets
        self.guess: list | tuple | None = None  # ... as this QP's first guess

    def reset_multipliers(self) -> None:
        """Start from zero dynamics' multipliers (sets guessed from the unbounded step)."""
        self._lam0[:] = 0.0

    def shift_warm_start(self) -> None:
        """This period's guess: the last settled sets and multipliers one stage on, or None
        when the last QP had no bound."""
        if self.settled is None:
            self.guess = None
            return
        self.guess = [self._layout.shift_flags(flags) for flags in self.settled]
        self._layout.shift_dynamics_rows(self._lam0)

    def solve(self, lo: np.ndarray, hi: np.ndarray, upper: np.ndarray, lower: np.ndarray, dw: np.ndarray) -> bool:
        """The QP with bounds lo <= step <= hi into dw, from the guessed sets `upper` / `lower`
        of steps at their bounds; False if it has not settled within ACTIVE_SET_MAX_ITER.

        Each solve is given the dynamics' multipliers of the one before (a proximal step: the
        dual regularisation's gap KKT_DUAL * lambda shrinks to KKT_DUAL times the change of
        lambda), so settled sets usually meet the dynamics already; where they do not yet,
        one more solve with the same sets does. Not when another SQP step follows this one
        (its inputs move by step_tol or more, and steps are left): the next linearisation
        takes up a gap within GAP_TOL, so only the period's last QP is solved to
        ACTIVE_SET_GAP_TOL (an inexact SQP, fewer solves for the same tracking)."""
        x, z = self._x, self._z
        for it in range(ACTIVE_SET_MAX_ITER + 1):
            np.logical_or(upper, lower, out=self.fixed, casting="unsafe")
            self._fixed_at[:] = np.where(upper, hi, np.where(lower, lo, 0.0))
            self._fixed_eval()
            self._stats["active_set_iter"] += 1
            np.copyto(self._lam0, self._lam)
            if not np.abs(z).max() < ACTIVE_SET_MAX_MULTIPLIER:
                return False  # the fixed set over-determines the dynamics (or a NaN): leave it to HPIPM
            new_upper, new_lower = z + (x - hi) > 0, z + (x - lo) < 0
            if np.array_equal(new_upper, upper) and np.array_equal(new_lower, lower):
                self._gap_eval()
                if (
                    self._gap[0] > ACTIVE_SET_GAP_TOL
                    and it < ACTIVE_SET_MAX_ITER
                    and not (self.step_follows and self._gap[0] <= GAP_TOL and np.abs(self._x_u).max() >= self.step_tol)
                ):
                    continue  # the same sets once more, from these multipliers
                if not (np.isfinite(x).all() and self._gap[0] <= GAP_TOL):
                    return False
                np.clip(x, lo, hi, out=dw)
                self.settled = (upper, lower)
                return True
            upper, lower = new_upper, new_lower
        return False
