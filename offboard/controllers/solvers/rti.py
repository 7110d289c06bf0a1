"""Real-time iteration: Gauss-Newton SQP steps per period on the paper's OCP (usually one).

The same multiple-shooting problem as `IpoptSolver` (same cost, same RK4 step, same
yaw wrap, same bounds), linearised at the warm start (the shifted previous plan) and
solved as one QP per period (Diehl's real-time iteration), instead of IPOPT to convergence.

Why Gauss-Newton: the cost is a sum of squares 1/2 |r(w)|^2, so J_r' J_r is a positive
semi-definite Hessian that needs no second derivatives.

The QP: bounds rarely bind on the paper's flight, so its step without bounds (one sparse
LDL' of the KKT matrix, compiled) comes first. When it violates a bound, a primal-dual
active set holds the violating variables at their bounds (a stiff diagonal penalty, so the
KKT pattern and its symbolic factorisation never change) and releases those whose
multiplier turns negative, until the set settles: the QP's solution (checked against IPOPT
on the same QPs to 3e-4). hpipm through CasADi's conic interface was tried first and
returned steps that violate the linearised dynamics by 0.1-0.2 on these QPs (stage 0
without states), so it is not used.

Decision variables are stage-ordered, [u_0, z_1, u_1, z_2, ..., u_{N-1}, z_N];
x_0 is the measured state (a parameter, so stage 0 has no state). With a rate penalty
(R_rate != 0) the state is augmented, z_k = [x_k; u_{k-1}], so the penalty on
u_k - u_{k-1} stays stage-wise (the Hessian block-diagonal); without one z_k = x_k.

Calls go through CasADi function buffers (numpy arrays read and written in place): a plain
call converts every argument and costs more than the computation. With `jit=True` the
linearisation and LDL' step are compiled to C once and cached (see `codegen.py`).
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
KKT_PRIMAL = 1e-4
KKT_DUAL = 1e-7
# Weight that holds a variable at its bound in the active-set loop: off by |multiplier| / 1e8.
HOLD_WEIGHT = 1e8
# Largest residual of the linearised dynamics accepted from a held active set (normally ~1e-5).
GAP_TOL = 1e-3


class RtiSolver:
    """Gauss-Newton RTI: each step's QP by sparse LDL', with a primal-dual active set when bounds bind.

    max_sqp_iter: SQP steps per solve at most. One is Diehl's real-time iteration; on the
    paper's flight it tracks 1.3% (adaptive) to 2.6% (nominal) worse than IPOPT, because
    after a fast change one Gauss-Newton step from the shifted plan is not yet converged.
    Up to 3, stopping once the plan's inputs move by less than step_tol, stays within 0.3%
    for all four controllers at about 1.1 steps per period on average (README, Benchmarks).
    step_tol: stop iterating when the largest change of a planned input falls below it
    (rad/s or m/s of command).
    max_active_set_iter: KKT solves allowed to settle the active set; beyond, the solve
    fails (ok=False) and the NMPC falls back.
    jit: compile the linearisation and the KKT solve to C (cached; see `build_info`).
    """

    name = "rti"

    def __init__(self, spec: OcpSpec, max_sqp_iter: int = 3, step_tol: float = 0.1,
                 max_active_set_iter: int = 25, jit: bool = False,
                 cache_dir=None):
        if max_sqp_iter < 1:
            raise ValueError("max_sqp_iter must be >= 1")
        self.spec = spec
        self.max_sqp_iter = max_sqp_iter
        self.step_tol = step_tol
        self.max_active_set_iter = max_active_set_iter
        N = self._N = spec.horizon_steps
        self._rate = bool(np.any(np.asarray(spec.R_rate, float) > 0))
        nz = self._nz = NX + (NU if self._rate else 0)
        stage = NU + nz
        n = self._n = N * stage
        self._u_idx = np.array([[k * stage + i for i in range(NU)] for k in range(N)])
        self._z_idx = np.array([[k * stage + NU + i for i in range(nz)] for k in range(N)])  # z_1..z_N

        started = time.perf_counter()
        lin = self._linearisation(spec)
        kkt = self._kkt_solve(lin)
        self.build_info = {"jit": jit, "cached": None, "compile_s": 0.0, "library": None}
        if jit:
            from offboard.controllers.solvers.codegen import compiled
            (lin_c, kkt), info = compiled([lin, kkt], "rti_nmpc", cache_dir=cache_dir)
            self.build_info.update(info)
        else:
            lin_c = lin
        self._fns = (lin_c, kkt)   # keep the Functions alive while their buffers are used
        H_sp, A_sp = lin.sparsity_out(0), lin.sparsity_out(2)
        self.build_info["build_s"] = round(time.perf_counter() - started, 3)

        # zero-copy evaluation: the Functions read and write these arrays in place
        m = A_sp.size1()
        self._w, self._p = np.zeros(n), np.zeros(lin.nnz_in(1))
        self._H, self._g = np.zeros(H_sp.nnz()), np.zeros(n)
        self._A, self._c = np.zeros(A_sp.nnz()), np.zeros(m)
        self._dw, self._resid, self._gap = np.zeros(n), np.zeros(n), np.zeros(1)
        self._hold, self._target = np.zeros(n), np.zeros(n)
        self._lin_buf, self._lin_eval = self._bind(lin_c, (self._w, self._p),
                                                   (self._H, self._g, self._A, self._c))
        self._kkt_buf, self._kkt_eval = self._bind(
            kkt, (self._H, self._g, self._A, self._c, self._hold, self._target), (self._dw, self._resid, self._gap))
        self._lo, self._hi = np.zeros(n), np.zeros(n)   # bounds of the step dw
        self._qrqp = None   # built on first need

        lbx_s, ubx_s, lbu, ubu = spec.bounds()
        lb, ub = np.empty(n), np.empty(n)
        for k in range(N):
            lb[self._u_idx[k]], ub[self._u_idx[k]] = lbu, ubu
            lb[self._z_idx[k, :NX]], ub[self._z_idx[k, :NX]] = lbx_s, ubx_s
            if self._rate:
                lb[self._z_idx[k, NX:]], ub[self._z_idx[k, NX:]] = -np.inf, np.inf
        self._lb, self._ub = lb, ub
        self._mu_max = np.asarray(spec.mu_max, float)
        self._nu_max = np.asarray(spec.nu_max, float)
        # QPs where a bound was active, and the KKT solves their active set took
        self.qp_stats = {"active_set": 0, "active_set_iter": 0, "unsettled": 0}

    @staticmethod
    def _bind(fn: ca.Function, args, results):
        """A buffer for `fn` reading `args` and writing `results` (numpy arrays, in place)."""
        buf, evaluate = fn.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(results):
            buf.set_res(i, memoryview(a))
        buf._keep = (args, results)   # the buffer holds raw pointers into these
        return buf, evaluate

    def _linearisation(self, spec: OcpSpec) -> ca.Function:
        """(w, p) -> (H = J_r' J_r, g = J_r' r, A = dc/dw, c): the Gauss-Newton QP data."""
        N = self._N
        F = spec.discrete_dynamics()
        w = ca.SX.sym("w", self._n)
        x0 = ca.SX.sym("x0", NX)
        ref = ca.SX.sym("ref", 4, N + 1)
        uff = ca.SX.sym("uff", NU, N)
        dist = ca.SX.sym("d", NU, N)
        u_prev = ca.SX.sym("u_prev", NU)
        Lq, Lr, Lrr = (ca.DM(np.sqrt(np.asarray(v, float))) for v in (spec.Q, spec.R, spec.R_rate))
        u = [w[self._u_idx[k].tolist()] for k in range(N)]
        z = [w[self._z_idx[k].tolist()] for k in range(N)]   # z[k] is z_{k+1}
        residuals, gaps = [], []
        x_k, u_before = x0, u_prev
        for k in range(N):
            residuals.append(Lq * spec.tracking_error(x_k, ref[:, k]))
            residuals.append(Lr * (u[k] - uff[:, k]))
            if self._rate:
                residuals.append(Lrr * (u[k] - u_before))
            x_next = F(x_k, u[k], dist[:, k])
            gaps.append((ca.vertcat(x_next, u[k]) if self._rate else x_next) - z[k])
            x_k, u_before = z[k][:NX], (z[k][NX:] if self._rate else None)
        residuals.append(Lq * spec.tracking_error(x_k, ref[:, N]))
        r = ca.vertcat(*residuals)
        c = ca.vertcat(*gaps)
        J = ca.jacobian(r, w)
        p = ca.vertcat(x0, ca.vec(ref), ca.vec(uff), ca.vec(dist), u_prev)
        return ca.Function("rti_linearisation", [w, p],
                           # g and c dense: numpy reads them as full vectors through the buffers
                           [ca.mtimes(J.T, J), ca.densify(ca.mtimes(J.T, r)), ca.jacobian(c, w), ca.densify(c)],
                           ["w", "p"], ["H", "g", "A", "c"])

    def _kkt_solve(self, lin: ca.Function) -> ca.Function:
        """(H, g, A, c, hold, target) -> (dw, r, gap): the QP step without its bounds, with the
        variables where hold = 1 pulled to target by a stiff penalty HOLD_WEIGHT, and the
        stationarity residual r = H dw + g + A' y (at a held variable, minus its bound
        multiplier: <= 0 at an upper bound, >= 0 at a lower one), and the largest residual
        of the linearised dynamics (~KKT_DUAL * multiplier; large when the held bounds
        cannot be met: the QP is infeasible).

        The penalty only changes diagonal entries, so every active set has the same KKT
        pattern (one symbolic LDL') and no zero pivot appears."""
        H = ca.MX.sym("H", lin.sparsity_out(0))
        g = ca.MX.sym("g", lin.sparsity_out(1))
        A = ca.MX.sym("A", lin.sparsity_out(2))
        c = ca.MX.sym("c", lin.sparsity_out(3))
        n, m = H.size1(), A.size1()
        hold, target = ca.MX.sym("hold", n), ca.MX.sym("target", n)
        K = ca.blockcat([[H + KKT_PRIMAL * ca.DM.eye(n) + HOLD_WEIGHT * ca.diag(hold), A.T],
                         [A, -KKT_DUAL * ca.DM.eye(m)]])
        sol = ca.solve(K, ca.vertcat(HOLD_WEIGHT * hold * target - g, -c), "ldl")
        dw, y = sol[:n], sol[n:]
        r = ca.mtimes(H, dw) + g + ca.mtimes(A.T, y)
        gap = ca.norm_inf(ca.mtimes(A, dw) + c)
        return ca.Function("rti_kkt", [H, g, A, c, hold, target], [dw, r, gap],
                           ["H", "g", "A", "c", "hold", "target"], ["dw", "r", "gap"])

    def _qp_step(self, w: np.ndarray) -> tuple[bool, str]:
        """Solve the linearised QP at w into self._dw; (ok, status)."""
        dw, r, hold, target = self._dw, self._resid, self._hold, self._target
        lo, hi = self._lo, self._hi
        np.subtract(self._lb, w, out=lo)
        np.subtract(self._ub, w, out=hi)
        hold[:] = 0.0
        self._kkt_eval()
        up, down = dw > hi, dw < lo
        if not (up.any() or down.any()):
            return True, ""
        # primal-dual active set: hold violators at their bound, release a held variable
        # whose multiplier turns negative; repeat until the set stops changing
        self.qp_stats["active_set"] += 1
        for _ in range(self.max_active_set_iter):
            held = up | down
            hold[:] = held
            np.copyto(target, np.where(up, hi, lo), where=held)
            self._kkt_eval()
            self.qp_stats["active_set_iter"] += 1
            new_up = (up & (r < 0)) | (~held & (dw > hi + 1e-9))
            new_down = (down & (r > 0)) | (~held & (dw < lo - 1e-9))
            if np.array_equal(new_up, up) and np.array_equal(new_down, down):
                if self._gap[0] > GAP_TOL:
                    return False, f"QP infeasible: bounds leave a dynamics gap of {self._gap[0]:.3g}"
                np.clip(dw, lo, hi, out=dw)   # held ones sit within 1/HOLD_WEIGHT of their bound
                return True, ""
            up, down = new_up, new_down
        # the active set cycles (rare: many bounds at once): CasADi's active-set QP solver
        self.qp_stats["unsettled"] += 1
        return self._backstop(lo, hi)

    def _backstop(self, lo: np.ndarray, hi: np.ndarray) -> tuple[bool, str]:
        H_sp, A_sp = self._fns[0].sparsity_out(0), self._fns[0].sparsity_out(2)
        if self._qrqp is None:
            self._qrqp = ca.conic("rti_backstop", "qrqp", {"h": H_sp, "a": A_sp},
                                  {"print_iter": False, "print_header": False, "print_info": False,
                                   "error_on_fail": False, "max_iter": 200})
        b = -self._c
        sol = self._qrqp(h=ca.DM(H_sp, self._H), g=self._g, a=ca.DM(A_sp, self._A), lba=b, uba=b,
                         lbx=lo, ubx=hi, x0=np.clip(self._dw, lo, hi))
        step = np.asarray(sol["x"]).ravel()
        ok = bool(self._qrqp.stats().get("success", False)) and bool(np.all(np.isfinite(step)))
        if ok:   # trust but verify: linearised dynamics and bounds (an infeasible QP ends here)
            gap = np.asarray(ca.mtimes(ca.DM(A_sp, self._A), step)).ravel() + self._c
            ok = bool(np.max(np.abs(gap)) < 1e-6 and np.all(step >= lo - 1e-8) and np.all(step <= hi + 1e-8))
        if not ok:
            return False, f"active set did not settle in {self.max_active_set_iter} KKT solves; qrqp failed"
        np.clip(step, lo, hi, out=self._dw)
        return True, ""

    def _pack(self, guess_x: np.ndarray, guess_mu: np.ndarray, mu_prev: np.ndarray) -> None:
        W = self._w.reshape(self._N, NU + self._nz)   # a view: one row per stage [u_k, z_k+1]
        W[:, :NU] = guess_mu
        W[:, NU:NU + NX] = guess_x[1:]
        if self._rate:
            W[0, NU + NX:] = mu_prev
            W[1:, NU + NX:] = guess_mu[:-1]

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        start = time.perf_counter()
        p = self._p
        o = 0
        for part in (params.x0, params.eta_ref, params.mu_ff, params.d, params.mu_prev):
            p[o:o + part.size] = part.ravel()
            o += part.size
        self._pack(guess_x, guess_mu, params.mu_prev)
        w, dw = self._w, self._dw
        ok, status, sqp = True, "", 0
        for sqp in range(1, self.max_sqp_iter + 1):
            self._lin_eval()
            ok, status = self._qp_step(w)
            if ok and not np.all(np.isfinite(dw)):
                ok, status = False, "non-finite step"
            if not ok:
                break
            w += dw
            if np.max(np.abs(dw.reshape(self._N, NU + self._nz)[:, :NU])) < self.step_tol:
                break
        W = w.reshape(self._N, NU + self._nz)
        x = np.empty((self._N + 1, NX))
        x[0] = params.x0
        x[1:] = W[:, NU:NU + NX]
        # held variables sit within 1/HOLD_WEIGHT of their bound; make the bound exact
        mu = np.clip(W[:, :NU], -self._mu_max, self._mu_max)
        if ok:
            status = "Solve_Succeeded" + (f" ({sqp} SQP steps)" if sqp > 1 else "")
        return OcpSolution(mu, x, ok, status, sqp, time.perf_counter() - start)
