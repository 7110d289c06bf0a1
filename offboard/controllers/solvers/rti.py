"""Real-time iteration: Gauss-Newton SQP steps per period on the paper's OCP (one to four).

The same multiple-shooting problem as `IpoptSolver` (same cost, same RK4 step, same
yaw wrap, same bounds), linearised at the warm start (the shifted previous plan) and
solved as one QP per period (Diehl's real-time iteration), instead of IPOPT to convergence.

Why Gauss-Newton: the cost is a sum of squares 1/2 |r(w)|^2, so J_r' J_r is a positive
semi-definite Hessian that needs no second derivatives.

The QP: bounds rarely bind on the paper's flight, so its step without bounds (one sparse
LDL' of the KKT matrix, compiled) comes first. When that step leaves a bound, a primal-dual
active-set iteration fixes the steps at the bounds they cross and solves the rest with the
same compiled LDL' (the fixed ones eliminated in place), freeing and fixing until the sets
repeat: on saturated flights ~1.5 solves per bounded QP (~0.1 ms). Where it does not settle
(velocity bounds that over-determine the dynamics), HPIPM solves the QP with its bounds (a
structured interior-point method: one Riccati recursion per iteration, through CasADi's
conic interface given the stage structure; ~1 ms). Both answers are checked (linearised
dynamics, bounds, finiteness) before use; measured against IPOPT on the same QPs to ~1e-8
(tests/unit/controllers/test_rti_qp.py).

Only the input bounds are hard. The velocity bounds (eq. 11d) can make a QP infeasible
when the vehicle already moves faster than nu_max or a disturbance pushes it beyond what
mu_max can hold: the QP is then solved again with the input bounds only, and the status
says "state bounds relaxed" (counted in `qp_stats`), instead of failing to hold.

Decision variables are stage-ordered, [u_0, z_1, u_1, z_2, ..., u_{N-1}, z_N];
x_0 is the measured state (a parameter, so stage 0 has no state). With a rate penalty
(R_rate != 0) the state is augmented, z_k = [x_k; u_{k-1}], so the penalty on
u_k - u_{k-1} stays stage-wise (the Hessian block-diagonal); without one z_k = x_k.
This is HPIPM's OCP layout with nx_0 = 0, and the rows of the dynamics Jacobian are
[B_0 -I; A_1 B_1 -I; ...] in stage order, as it requires.

Calls go through CasADi function buffers (numpy arrays read and written in place): a plain
call converts every argument and costs more than the computation. With `jit=True` the
linearisation and LDL' step are compiled to C once and cached (see `codegen.py`); HPIPM is
called as it is (it is compiled already).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU, NX, OcpParams, OcpSolution, OcpSpec

# Regularisation of the KKT matrix [[H + d_p I, A'], [A, -d_d I]]: quasi-definite, so a
# sparse LDL' without pivoting exists for any ordering. d_p is a proximal term on the step
# (Levenberg-Marquardt: the SQP fixed point is unchanged; H is singular on nu without it);
# d_d leaves a gap of d_d * multiplier (~1e-5 here). Smaller values lose accuracy in the
# LDL' (measured against a dense solve: 1e-9/1e-9 errs by 3e-3, 1e-4/1e-7 by 6e-8).
# The bounded QP is the same QP: HPIPM gets H + d_p I too.
KKT_PRIMAL = 1e-4
KKT_DUAL = 1e-7
# HPIPM: "speed" mode, residual tolerances well below what a command needs; 8-15 iterations
# on bound-active QPs of this problem (~1-2 ms). INF stands for a missing bound (the eta
# states): a finite stand-in far outside any step keeps its complementarity term harmless.
HPIPM_OPTIONS = {
    "mode": "speed",
    "iter_max": 30,
    "res_g_max": 1e-9,
    "res_b_max": 1e-9,
    "res_d_max": 1e-9,
    "res_m_max": 1e-9,
}
HPIPM_INF = 1e4
# What a bounded step must meet to be used: linearised dynamics and bounds (absolute).
GAP_TOL = 1e-6
# Active-set iterations on a bounded QP before HPIPM takes it (2-4 are typical here).
ACTIVE_SET_MAX_ITER = 8
# Settled sets are solved once more from their own multipliers until the dynamics gap is below
# this (a tighter target than GAP_TOL: as exact as HPIPM's answers, ~1e-8 against IPOPT's).
ACTIVE_SET_GAP_TOL = 1e-8
# A bound multiplier beyond this means the fixed steps leave the dynamics no solution (the
# dual regularisation then answers with multipliers ~1/KKT_DUAL): the iteration gives up.
ACTIVE_SET_MAX_MULTIPLIER = 1e5
BOUND_TOL = 1e-6


class RtiSolver:
    """Gauss-Newton RTI: each step's QP by sparse LDL', or by HPIPM when a bound binds.

    max_sqp_iter: SQP steps per solve at most. One is Diehl's real-time iteration; on the
    paper's flight it tracks 1.3% (adaptive) to 2.6% (nominal) worse than IPOPT, because
    after a fast change one Gauss-Newton step from the shifted plan is not yet converged.
    Where the command bounds bind (saturation-paper-x1.5) one step is further off (4.7%
    behind IPOPT for adaptive_mod): the plan at the bound is curved by the yaw and the
    velocity bounds, and Gauss-Newton needs several steps to settle there after a change.
    Up to 4, stopping once the plan's inputs move by less than step_tol, stays within 0.4%
    of IPOPT on both flights at 1.0-2.7 steps per period on average (README, Benchmarks;
    adaptive on the saturated one excepted, where IPOPT's own tolerance moves the RMSE by
    3%: docs/derivation.md section 7).
    step_tol: stop iterating when the largest change of a planned input falls below it
    (rad/s or m/s of command).
    max_hpipm_sqp_iter: SQP steps at most once a step's QP needed HPIPM (~1 ms, where an
    unbounded step or an active-set QP costs ~0.05-0.1 ms): 1 keeps such a period at one
    HPIPM solve, the real-time iteration proper; QPs the active-set iteration settles count
    as any other step.
    jit: compile the linearisation and the KKT solve to C (cached; see `build_info`).
    """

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
        self.step_tol = step_tol
        self.max_hpipm_sqp_iter = max_hpipm_sqp_iter
        N = self._N = spec.horizon_steps
        self._rate = bool(np.any(np.asarray(spec.R_rate, float) > 0))
        nz = self._nz = NX + (NU if self._rate else 0)
        stage = NU + nz
        n = self._n = N * stage
        self._u_idx = np.array([[k * stage + i for i in range(NU)] for k in range(N)])
        self._z_idx = np.array([[k * stage + NU + i for i in range(nz)] for k in range(N)])  # z_1..z_N

        self._n_p = NX + 4 * (N + 1) + 2 * NU * N + NU  # p = [x0, vec(eta_d), vec(mu_ff), vec(d), mu_prev]
        started = time.perf_counter()
        # compiled: the staged form (small code); interpreted: the whole-horizon SX expression,
        # which CasADi's SX machine runs faster than the MX map (the same values, tested)
        lin = self._linearisation(spec) if jit else self._linearisation_whole(spec)
        kkt = self._kkt_solve(lin)
        kkt_fixed = self._kkt_fixed_solve(lin)
        self.build_info = {"jit": jit, "cached": None, "compile_s": 0.0, "library": None}
        if jit:
            from offboard.controllers.solvers.codegen import compiled

            (lin_c, kkt, kkt_fixed), info = compiled([lin, kkt, kkt_fixed], "rti_nmpc", cache_dir=cache_dir)
            self.build_info.update(info)
        else:
            lin_c = lin
        self._fns = (lin_c, kkt, kkt_fixed)  # keep the Functions alive while their buffers are used
        H_sp, A_sp = lin.sparsity_out(0), lin.sparsity_out(2)
        self._H_sp, self._A_sp = H_sp, A_sp
        # the bounded QP: H + KKT_PRIMAL I (its pattern has the full diagonal), the same A
        self._Hq_sp = H_sp + ca.Sparsity.diag(n)
        self._diag = np.asarray(ca.DM(ca.project(ca.DM.eye(n), self._Hq_sp)).nonzeros()) * KKT_PRIMAL
        slot = (
            np.asarray(ca.project(ca.DM(H_sp, np.arange(1, H_sp.nnz() + 1)), self._Hq_sp).nonzeros(), int) - 1
        )  # each Hq entry's slot in H, or -1
        self._hq_at, self._hq_from = np.flatnonzero(slot >= 0), slot[slot >= 0]
        self._Hq = np.zeros(self._Hq_sp.nnz())
        self._hpipm = ca.conic(
            "rti_qp",
            "hpipm",
            {"h": self._Hq_sp, "a": A_sp},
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
        A_sym, c_sym, dw_sym = ca.MX.sym("A", A_sp), ca.MX.sym("c", A_sp.size1()), ca.MX.sym("dw", n)
        gap_fn = ca.Function("rti_gap", [A_sym, c_sym, dw_sym], [ca.norm_inf(ca.mtimes(A_sym, dw_sym) + c_sym)])
        self._qp_fns = (self._hpipm, gap_fn)
        self.build_info["build_s"] = round(time.perf_counter() - started, 3)

        # zero-copy evaluation: the Functions read and write these arrays in place
        m = A_sp.size1()
        self._w, self._p = np.zeros(n), np.zeros(lin.nnz_in(1))
        self._H, self._g = np.zeros(H_sp.nnz()), np.zeros(n)
        self._A, self._c = np.zeros(A_sp.nnz()), np.zeros(m)
        self._dw = np.zeros(n)
        self._dw_u = self._dw.reshape(N, stage)[:, :NU]  # a view: the steps of the inputs
        self._lin_buf, self._lin_eval = self._bind(lin_c, (self._w, self._p), (self._H, self._g, self._A, self._c))
        self._kkt_buf, self._kkt_eval = self._bind(kkt, (self._H, self._g, self._A, self._c), (self._dw,))
        # the active-set iteration's KKT solve: which steps are fixed, and where
        self._fixed, self._fixed_at = np.zeros(n), np.zeros(n)
        self._as_x, self._as_z = np.zeros(n), np.zeros(n)
        self._as_x_u = self._as_x.reshape(N, stage)[:, :NU]  # a view: its steps of the inputs
        self._step_follows = False  # this QP's step is not the period's last if it is large
        self._lam0, self._lam = np.zeros(A_sp.size1()), np.zeros(A_sp.size1())
        self._fixed_buf, self._fixed_eval = self._bind(
            kkt_fixed,
            (self._H, self._g, self._A, self._c, self._fixed, self._fixed_at, self._lam0),
            (self._as_x, self._as_z, self._lam),
        )
        self._lo, self._hi = np.zeros(n), np.zeros(n)  # bounds of the step dw
        # HPIPM reads H + KKT_PRIMAL I, g, A, -c (both sides of the dynamics) and the step's
        # bounds, cold-started. A buffer evaluated a second time returned steps that break the
        # linearised dynamics by 0.1-0.3 (CasADi 3.8: its memory keeps state of the first solve),
        # so each bounded QP binds a fresh buffer to these arrays (~0.3 ms cheaper than a call)
        self._neg_c, self._q_lo, self._q_hi, self._q_x = np.zeros(m), np.zeros(n), np.zeros(n), np.zeros(n)
        self._q_args = (
            self._Hq,
            self._g,
            self._A,
            self._neg_c,
            self._neg_c,
            self._q_lo,
            self._q_hi,
            np.zeros(n),
            np.zeros(n),
            np.zeros(m),
        )
        self._q_res = (self._q_x, np.zeros(1), np.zeros(m), np.zeros(n))
        self._gap = np.zeros(1)
        self._gap_buf, self._gap_eval = self._bind(gap_fn, (self._A, self._c, self._q_x), (self._gap,))
        self._gap_x_buf, self._gap_x_eval = self._bind(gap_fn, (self._A, self._c, self._as_x), (self._gap,))
        self.hpipm_stats: dict = {}
        self._settled: tuple[np.ndarray, np.ndarray] | None = None  # the last bounded QP's sets
        self._guess: list | None = None  # ... as this QP's first guess

        lbx_s, ubx_s, lbu, ubu = spec.bounds()
        lb, ub = np.empty(n), np.empty(n)
        for k in range(N):
            lb[self._u_idx[k]], ub[self._u_idx[k]] = lbu, ubu
            lb[self._z_idx[k, :NX]], ub[self._z_idx[k, :NX]] = lbx_s, ubx_s
            if self._rate:
                lb[self._z_idx[k, NX:]], ub[self._z_idx[k, NX:]] = -np.inf, np.inf
        self._lb, self._ub = lb, ub
        self._state_bounded = np.isin(np.arange(n), self._z_idx.ravel()) & np.isfinite(ub)
        self._mu_max = np.asarray(spec.mu_max, float)
        # QPs solved with their bounds, HPIPM iterations, and solves with the state bounds relaxed
        self.qp_stats = {"bounded": 0, "hpipm_iter": 0, "relaxed": 0, "active_set_iter": 0, "hpipm": 0}
        self.parts_ms: dict[str, float] = {}  # last solve: linearisation (QP data) and QP solves

    @staticmethod
    def _bind(fn: ca.Function, args, results):
        """A buffer for `fn` reading `args` and writing `results` (numpy arrays, in place)."""
        buf, evaluate = fn.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(results):
            buf.set_res(i, memoryview(a))
        buf._keep = (args, results)  # the buffer holds raw pointers into these
        return buf, evaluate

    def _stage_terms(self, spec: OcpSpec, x, u, u_before, z_next, ref, uff, dist):
        """Stage k's least-squares residuals and its dynamics gap (the OCP of eq. 11, one
        interval): x = x_k, u = u_k, u_before = u_{k-1} (None without a rate penalty)."""
        Lq, Lr, Lrr = (ca.DM(np.sqrt(np.asarray(v, float))) for v in (spec.Q, spec.R, spec.R_rate))
        residuals = [Lq * spec.tracking_error(x, ref), Lr * (u - uff)]
        if self._rate:
            residuals.append(Lrr * (u - u_before))
        x_next = spec.discrete_dynamics()(x, u, dist)
        gap = (ca.vertcat(x_next, u) if self._rate else x_next) - z_next
        return ca.vertcat(*residuals), gap

    def _terminal_terms(self, spec: OcpSpec, x, ref):
        return ca.DM(np.sqrt(np.asarray(spec.Q, float))) * spec.tracking_error(x, ref)

    def _linearisation_whole(self, spec: OcpSpec) -> ca.Function:
        """(w, p) -> (H = J_r' J_r, g = J_r' r, A = dc/dw, c): the Gauss-Newton QP data, as one
        expression over the whole horizon (what `rti` runs; `_linearisation` is tested against it)."""
        N = self._N
        w, p = ca.SX.sym("w", self._n), ca.SX.sym("p", self._n_p)
        x0, ref, uff, dist, u_prev = self._split_p(p)
        u = [w[self._u_idx[k].tolist()] for k in range(N)]
        z = [w[self._z_idx[k].tolist()] for k in range(N)]  # z[k] is z_{k+1}
        residuals, gaps = [], []
        x_k, u_before = x0, u_prev
        for k in range(N):
            r_k, c_k = self._stage_terms(spec, x_k, u[k], u_before, z[k], ref[:, k], uff[:, k], dist[:, k])
            residuals.append(r_k)
            gaps.append(c_k)
            x_k, u_before = z[k][:NX], (z[k][NX:] if self._rate else None)
        residuals.append(self._terminal_terms(spec, x_k, ref[:, N]))
        r, c = ca.vertcat(*residuals), ca.vertcat(*gaps)
        J = ca.jacobian(r, w)
        return ca.Function(
            "rti_linearisation_whole",
            [w, p],
            # g and c dense: numpy reads them as full vectors through the buffers
            [ca.mtimes(J.T, J), ca.densify(ca.mtimes(J.T, r)), ca.jacobian(c, w), ca.densify(c)],
            ["w", "p"],
            ["H", "g", "A", "c"],
        )

    def _split_p(self, p):
        N, o = self._N, 0
        parts = []
        for rows, cols in ((NX, 1), (4, N + 1), (NU, N), (NU, N), (NU, 1)):
            parts.append(ca.reshape(p[o : o + rows * cols], rows, cols))
            o += rows * cols
        return parts

    def _linearisation(self, spec: OcpSpec) -> ca.Function:
        """(w, p) -> (H, g, A, c), the same as `_linearisation_whole`, as one stage's Function
        called N times in a loop (a map): a few kB of code instead of ~0.5 MB of straight-line
        code, which costs 0.1-0.2 ms to fetch when the period starts with cold caches.

        Stage k's own variables y_k = [z_k; u_k] (z_0 = [x0; u_prev] is a parameter) are
        contiguous in w, and every residual and gap of stage k depends on y_k and z_{k+1}
        only, so H is block-diagonal in the y_k and A's rows of stage k are [dc_k/dy_k, -I]."""
        N, nz, NUk = self._N, self._nz, NU
        y = ca.SX.sym("y", nz + NUk)
        z_next = ca.SX.sym("z_next", nz)
        ref, uff, dist = ca.SX.sym("ref", 4), ca.SX.sym("uff", NUk), ca.SX.sym("d", NUk)
        zk, uk = y[:nz], y[nz:]
        r_k, c_k = self._stage_terms(spec, zk[:NX], uk, zk[NX:] if self._rate else None, z_next, ref, uff, dist)
        Jr = ca.jacobian(r_k, y)
        stage = ca.Function(
            "rti_stage",
            [y, z_next, ref, uff, dist],
            [ca.mtimes(Jr.T, Jr), ca.densify(ca.mtimes(Jr.T, r_k)), ca.jacobian(c_k, y), ca.densify(c_k)],
        )
        zN, refN = ca.SX.sym("zN", nz), ca.SX.sym("refN", 4)
        rN = self._terminal_terms(spec, zN[:NX], refN)
        JN = ca.jacobian(rN, zN)
        terminal = ca.Function("rti_terminal", [zN, refN], [ca.mtimes(JN.T, JN), ca.densify(ca.mtimes(JN.T, rN))])

        w, p = ca.MX.sym("w", self._n), ca.MX.sym("p", self._n_p)
        x0, ref_all, uff_all, dist_all, u_prev = self._split_p(p)
        st = NUk + nz
        W = ca.reshape(w, st, N)  # column k: [u_k; z_{k+1}]
        U, Z = W[:NUk, :], W[NUk:, :]
        z0 = ca.vertcat(x0, u_prev) if self._rate else x0
        Zk = ca.horzcat(z0, Z[:, : N - 1])  # z_k for k = 0..N-1
        H_all, g_all, A_all, c_all = stage.map(N, "serial")(ca.vertcat(Zk, U), Z, ref_all[:, :N], uff_all, dist_all)
        HN, gN = terminal(Z[:, N - 1], ref_all[:, N])
        s = nz + NUk
        blocks = [H_all[nz:, nz:s]] + [H_all[:, k * s : (k + 1) * s] for k in range(1, N)] + [HN]
        grads = [g_all[nz:, 0]] + [g_all[:, k] for k in range(1, N)] + [gN]
        rows = []
        for k in range(N):  # the columns of y_k, then -I on z_{k+1}
            first = 0 if k == 0 else (k - 1) * st + NUk
            jac = A_all[:, nz:s] if k == 0 else A_all[:, k * s : (k + 1) * s]
            last = (k + 1) * st
            rows.append(ca.horzcat(ca.MX(nz, first), jac, -ca.MX.eye(nz), ca.MX(nz, self._n - last)))
        return ca.Function(
            "rti_linearisation",
            [w, p],
            [ca.diagcat(*blocks), ca.vertcat(*grads), ca.vertcat(*rows), ca.vec(c_all)],
            ["w", "p"],
            ["H", "g", "A", "c"],
        )

    def _kkt_solve(self, lin: ca.Function) -> ca.Function:
        """(H, g, A, c) -> dw: the QP step without its bounds, from the regularised KKT system."""
        H = ca.MX.sym("H", lin.sparsity_out(0))
        g = ca.MX.sym("g", lin.sparsity_out(1))
        A = ca.MX.sym("A", lin.sparsity_out(2))
        c = ca.MX.sym("c", lin.sparsity_out(3))
        n, m = H.size1(), A.size1()
        K = ca.blockcat([[H + KKT_PRIMAL * ca.DM.eye(n), A.T], [A, -KKT_DUAL * ca.DM.eye(m)]])
        dw = ca.solve(K, ca.vertcat(-g, -c), "ldl")[:n]
        return ca.Function("rti_kkt", [H, g, A, c], [dw], ["H", "g", "A", "c"], ["dw"])

    def _kkt_fixed_solve(self, lin: ca.Function) -> ca.Function:
        """(H, g, A, c, fixed, at, lam0) -> (dw, z, lam): the QP step with the steps where
        `fixed` is 1 held at `at`, the bounds' multipliers z = -(H dw + g + A' lam) there (0
        elsewhere) and the dynamics' multipliers lam.

        The fixed steps are eliminated in place (their rows and columns of the KKT matrix
        replaced by the identity), so the matrix keeps the unbounded step's pattern and its
        LDL' the same cost; H carries the same proximal term as the unbounded step's. The
        dual regularisation leaves a dynamics gap KKT_DUAL * lam; given lam0 = the lam of a
        solve with the same sets, the gap of the next shrinks by KKT_DUAL times (a proximal
        step on the multipliers: its fixed point meets the dynamics exactly)."""
        H = ca.MX.sym("H", lin.sparsity_out(0))
        g = ca.MX.sym("g", lin.sparsity_out(1))
        A = ca.MX.sym("A", lin.sparsity_out(2))
        c = ca.MX.sym("c", lin.sparsity_out(3))
        n, m = H.size1(), A.size1()
        fixed, at, lam0 = ca.MX.sym("fixed", n), ca.MX.sym("at", n), ca.MX.sym("lam0", m)
        free = 1 - fixed
        P = ca.diag(free)
        Hr = H + KKT_PRIMAL * ca.DM.eye(n)
        K = ca.blockcat(
            [
                [ca.mtimes(P, ca.mtimes(Hr, P)) + ca.diag(fixed), ca.mtimes(P, A.T)],
                [ca.mtimes(A, P), -KKT_DUAL * ca.DM.eye(m)],
            ]
        )
        b = fixed * at
        sol = ca.solve(K, ca.vertcat(-free * (g + ca.mtimes(Hr, b)), -(c + ca.mtimes(A, b)) - KKT_DUAL * lam0), "ldl")
        dw, lam = free * sol[:n] + b, sol[n:]
        z = -fixed * (ca.mtimes(Hr, dw) + g + ca.mtimes(A.T, lam))
        return ca.Function(
            "rti_kkt_fixed",
            [H, g, A, c, fixed, at, lam0],
            [dw, z, lam],
            ["H", "g", "A", "c", "fixed", "at", "lam0"],
            ["dw", "z", "lam"],
        )

    def _active_set(self, lo: np.ndarray, hi: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> bool:
        """The bounded QP by a primal-dual active-set iteration (Hintermueller, Ito and Kunisch's
        semismooth Newton on box bounds) into self._dw, from the guessed sets `upper` / `lower`
        of steps at their bounds; False if it has not settled within ACTIVE_SET_MAX_ITER
        (HPIPM then solves it).

        The steps of the sets are fixed at their bounds, the rest solved for; then a fixed step
        whose multiplier pulls it inside is freed and a free one beyond its bound fixed, until
        the sets repeat. Settled sets satisfy the QP's KKT conditions, so this is the QP's
        solution, not a heuristic. Each solve is given the dynamics' multipliers of the one
        before (a proximal step: the dual regularisation's gap KKT_DUAL * lambda shrinks to
        KKT_DUAL times the change of lambda), so settled sets also meet the dynamics to ~1e-9;
        where they do not yet, one more solve with the same sets does. Not when another SQP
        step follows this one (its inputs move by step_tol or more, and steps are left): the
        next linearisation takes up a gap within GAP_TOL, so only the period's last QP is
        solved to ACTIVE_SET_GAP_TOL (an inexact SQP; it saves ~13 % of the solves when
        saturated, with the same tracking to 4 digits)."""
        x, z = self._as_x, self._as_z
        for it in range(ACTIVE_SET_MAX_ITER + 1):
            np.logical_or(upper, lower, out=self._fixed, casting="unsafe")
            self._fixed_at[:] = np.where(upper, hi, np.where(lower, lo, 0.0))
            self._fixed_eval()
            self.qp_stats["active_set_iter"] += 1
            np.copyto(self._lam0, self._lam)
            if not np.abs(z).max() < ACTIVE_SET_MAX_MULTIPLIER:
                return False  # the fixed set over-determines the dynamics (or a NaN): leave it to HPIPM
            new_upper, new_lower = z + (x - hi) > 0, z + (x - lo) < 0
            if np.array_equal(new_upper, upper) and np.array_equal(new_lower, lower):
                self._gap_x_eval()
                if (
                    self._gap[0] > ACTIVE_SET_GAP_TOL
                    and it < ACTIVE_SET_MAX_ITER
                    and not (
                        self._step_follows and self._gap[0] <= GAP_TOL and np.abs(self._as_x_u).max() >= self.step_tol
                    )
                ):
                    continue  # the same sets once more, from these multipliers
                if not (np.isfinite(x).all() and self._gap[0] <= GAP_TOL):
                    return False
                np.clip(x, lo, hi, out=self._dw)
                self._settled = (upper, lower)
                return True
            upper, lower = new_upper, new_lower
        return False

    def _shifted_sets(self):
        """The last settled sets and multipliers one stage on (the warm start shifts the plan
        so): the guess for this period's bounded QP, or None when the last QP had no bound."""
        if self._settled is None:
            return None
        st, nz = NU + self._nz, self._nz
        out = []
        for flags in self._settled:
            shifted = np.empty_like(flags)
            shifted[:-st], shifted[-st:] = flags[st:], flags[-st:]
            out.append(shifted)
        lam = self._lam0
        lam[:-nz], lam[-nz:] = lam[nz:].copy(), lam[-nz:].copy()
        return out

    def _qp_step(self, w: np.ndarray) -> tuple[bool, str]:
        """Solve the linearised QP at w into self._dw; (ok, status note)."""
        lo, hi = self._lo, self._hi
        np.subtract(self._lb, w, out=lo)
        np.subtract(self._ub, w, out=hi)
        guess, self._settled = self._guess, None
        if guess is not None and self._active_set(lo, hi, *guess):
            # bounds were active in the last QP: its sets, shifted, are the first guess (no unbounded step)
            if self._fixed.any():
                self.qp_stats["bounded"] += 1
            else:
                self._settled = None
            return True, ""
        self._kkt_eval()
        dw = self._dw
        if (dw <= hi).all() and (dw >= lo).all():
            return True, ""
        self.qp_stats["bounded"] += 1
        self._lam0[:] = 0.0
        if self._active_set(lo, hi, dw > hi, dw < lo):
            return True, ""
        self._settled = None
        self.qp_stats["hpipm"] += 1
        Hq = self._Hq
        np.copyto(Hq, self._diag)
        Hq[self._hq_at] += self._H[self._hq_from]
        np.negative(self._c, out=self._neg_c)
        ok, why = self._bounded(lo, hi)
        if ok:
            return True, ""
        # only the input bounds are hard: without the velocity bounds the QP is always feasible
        self.qp_stats["relaxed"] += 1
        ok, why2 = self._bounded(np.where(self._state_bounded, -np.inf, lo), np.where(self._state_bounded, np.inf, hi))
        if ok:
            return True, f"state bounds relaxed ({why})"
        return False, f"bounded QP failed: {why}; with the input bounds only: {why2}"

    def _bounded(self, lo: np.ndarray, hi: np.ndarray) -> tuple[bool, str]:
        """HPIPM on the QP with bounds lo <= dw <= hi into self._dw, checked; (ok, why not)."""
        self._q_lo[:], self._q_hi[:] = lo, hi
        buf, evaluate = self._bind(self._hpipm, self._q_args, self._q_res)
        evaluate()
        step = self._q_x
        stats = self.hpipm_stats = buf.stats()
        self.qp_stats["hpipm_iter"] += int(stats.get("iter_count", 0))
        if not np.all(np.isfinite(step)):
            return False, f"non-finite step (hpipm status {stats.get('return_status')})"
        self._gap_eval()
        gap = self._gap[0]
        excess = max(np.max(step - hi), np.max(lo - step))
        if gap > GAP_TOL or excess > BOUND_TOL:
            return False, (
                f"hpipm status {stats.get('return_status')}: dynamics gap {gap:.2g}, bound excess {excess:.2g}"
            )
        np.clip(step, lo, hi, out=self._dw)
        return True, ""

    def _pack(self, guess_x: np.ndarray, guess_mu: np.ndarray, mu_prev: np.ndarray) -> None:
        W = self._w.reshape(self._N, NU + self._nz)  # a view: one row per stage [u_k, z_k+1]
        W[:, :NU] = guess_mu
        W[:, NU : NU + NX] = guess_x[1:]
        if self._rate:
            W[0, NU + NX :] = mu_prev
            W[1:, NU + NX :] = guess_mu[:-1]

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        start = time.perf_counter()
        p = self._p
        o = 0
        for part in (params.x0, params.eta_ref, params.mu_ff, params.d, params.mu_prev):
            p[o : o + part.size] = part.ravel()
            o += part.size
        self._pack(guess_x, guess_mu, params.mu_prev)
        self._guess = self._shifted_sets()  # the last period's bounds, one stage on
        w, dw = self._w, self._dw
        ok, status, sqp, notes = True, "", 0, ""
        hpipm_before = self.qp_stats["hpipm"]
        clock = time.perf_counter
        t_lin = t_qp = 0.0
        for sqp in range(1, self.max_sqp_iter + 1):
            t0 = clock()
            self._lin_eval()
            t1 = clock()
            self._step_follows = sqp < self.max_sqp_iter  # a large step here is followed by another
            ok, status = self._qp_step(w)
            self._guess = self._settled  # the next SQP step's QP: the same plan, its sets as they are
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
        W = w.reshape(self._N, NU + self._nz)
        x = np.empty((self._N + 1, NX))
        x[0] = params.x0
        x[1:] = W[:, NU : NU + NX]
        mu = np.clip(W[:, :NU], -self._mu_max, self._mu_max)
        if ok:
            status = "Solve_Succeeded" + (f" ({sqp} SQP steps)" if sqp > 1 else "") + (f"; {notes}" if notes else "")
        self.parts_ms = {"qp_assembly": t_lin * 1e3, "qp_solve": t_qp * 1e3}
        return OcpSolution(mu, x, ok, status, sqp, time.perf_counter() - start)
