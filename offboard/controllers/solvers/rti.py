"""Real-time iteration: one Gauss-Newton SQP step per period on the paper's OCP.

The same multiple-shooting problem as `IpoptSolver` (same cost, same RK4 step, same
yaw wrap, same bounds), linearised at the warm start (the shifted previous plan) and
solved as one QP per period (Diehl's real-time iteration), instead of IPOPT to convergence.

Why Gauss-Newton: the cost is a sum of squares 1/2 |r(w)|^2, so J_r' J_r is a positive
semi-definite Hessian that needs no second derivatives.

The QP: bounds rarely bind on the paper's flight, so its step without bounds (one sparse
LDL' of the KKT matrix) is computed first, in the same call as the linearisation; when it
violates a bound, hpipm (a Riccati-based interior point for stage-structured QPs) solves
the bounded QP. Both give the same QP solution whenever the first is feasible.

Decision variables are stage-ordered as hpipm wants, [u_0, z_1, u_1, z_2, ..., u_{N-1}, z_N];
x_0 is the measured state (a parameter, so stage 0 has no state). With a rate penalty
(R_rate != 0) the state is augmented, z_k = [x_k; u_{k-1}], so the penalty on
u_k - u_{k-1} stays stage-wise; without one z_k = x_k.

Calls go through CasADi function buffers (numpy arrays read and written in place): a plain
call converts every argument and costs more than the computation. With `jit=True` the
linearisation and LDL' step are compiled to C once and cached (see `codegen.py`).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU, NX, OcpParams, OcpSolution, OcpSpec


# Regularisation of the KKT matrix [[H + delta I, A'], [A, -delta I]]: makes it
# quasi-definite, so a sparse LDL' without pivoting always exists; it moves the solution
# by O(delta) relative, far below every tolerance here.
KKT_DELTA = 1e-9


class RtiSolver:
    """Gauss-Newton RTI: an equality-constrained step by sparse LDL', hpipm when bounds bind.

    Each SQP step first solves the QP without its bounds (one sparse LDL' of the KKT
    matrix, in the same compiled call as the linearisation). If that step satisfies every
    bound, it is the QP's solution (the QP is convex); otherwise the bounded QP is solved by
    hpipm. Either way the returned plan meets the bounds on mu and nu.

    max_sqp_iter: SQP steps per solve (1 is the real-time iteration; more iterate to a
    local solution of the same NLP, which tests use to compare with IPOPT).
    step_tol: stop early when the largest step component falls below it.
    jit: compile the linearisation and the LDL' step to C (cached; see `build_info`).
    """

    name = "rti"

    def __init__(self, spec: OcpSpec, max_sqp_iter: int = 1, step_tol: float = 1e-8,
                 qp_iter_max: int = 50, jit: bool = False, cache_dir=None):
        if max_sqp_iter < 1:
            raise ValueError("max_sqp_iter must be >= 1")
        self.spec = spec
        self.max_sqp_iter = max_sqp_iter
        self.step_tol = step_tol
        N = self._N = spec.horizon_steps
        self._rate = bool(np.any(np.asarray(spec.R_rate, float) > 0))
        nz = self._nz = NX + (NU if self._rate else 0)
        stage = NU + nz
        n = self._n = N * stage
        self._u_idx = np.array([[k * stage + i for i in range(NU)] for k in range(N)])
        self._z_idx = np.array([[k * stage + NU + i for i in range(nz)] for k in range(N)])  # z_1..z_N

        started = time.perf_counter()
        lin = self._linearisation(spec)
        step = self._eq_step(lin)
        self.build_info = {"jit": jit, "cached": None, "compile_s": 0.0, "library": None}
        if jit:
            from offboard.controllers.solvers.codegen import compiled
            step, info = compiled(step, cache_dir=cache_dir)
            self.build_info.update(info)
        self._step_fn = step   # keep the Function alive while its buffer is used
        H_sp, A_sp = lin.sparsity_out(0), lin.sparsity_out(2)
        opts = {"N": N, "nx": [0] + [nz] * N, "nu": [NU] * N + [0], "ng": [0] * (N + 1),
                "print_time": False, "error_on_fail": False,
                "hpipm": {"mode": "balance", "iter_max": qp_iter_max}}
        self._qp = ca.conic("rti_qp", "hpipm", {"h": H_sp, "a": A_sp}, opts)
        self.build_info["build_s"] = round(time.perf_counter() - started, 3)

        # zero-copy evaluation: both Functions read and write these arrays in place
        m = A_sp.size1()
        self._w = np.zeros(n)
        self._p = np.zeros(step.nnz_in(1))
        self._dw = np.zeros(n)
        self._H, self._g = np.zeros(H_sp.nnz()), np.zeros(n)
        self._A, self._c = np.zeros(A_sp.nnz()), np.zeros(m)
        self._step_buf, self._step_eval = step.buffer()
        for i, a in enumerate((self._w, self._p)):
            self._step_buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._dw, self._H, self._g, self._A, self._c)):
            self._step_buf.set_res(i, memoryview(a))
        self._qp_lb, self._qp_ub, self._qp_b = np.zeros(n), np.zeros(n), np.zeros(m)
        self._qp_x = np.zeros(n)
        # hpipm's buffer needs every input and output bound (null pointers crash it)
        qp_in = (self._H, self._g, self._A, self._qp_b, self._qp_b, self._qp_lb, self._qp_ub,
                 np.zeros(n), np.zeros(n), np.zeros(m), np.zeros(0), np.zeros(0))
        qp_out = [self._qp_x] + [np.zeros(self._qp.nnz_out(i)) for i in range(1, self._qp.n_out())]
        self._qp_keep = (qp_in, qp_out)
        self._qp_buf, self._qp_eval = self._qp.buffer()
        for i, a in enumerate(qp_in):
            self._qp_buf.set_arg(i, memoryview(a))
        for i, a in enumerate(qp_out):
            self._qp_buf.set_res(i, memoryview(a))

        lbx_s, ubx_s, lbu, ubu = spec.bounds()
        lb, ub = np.empty(n), np.empty(n)
        for k in range(N):
            lb[self._u_idx[k]], ub[self._u_idx[k]] = lbu, ubu
            lb[self._z_idx[k, :NX]], ub[self._z_idx[k, :NX]] = lbx_s, ubx_s
            if self._rate:
                lb[self._z_idx[k, NX:]], ub[self._z_idx[k, NX:]] = -np.inf, np.inf
        self._lb, self._ub = lb, ub
        self.qp_solves = 0   # how often bounds were active and hpipm ran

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
                           [ca.mtimes(J.T, J), ca.mtimes(J.T, r), ca.jacobian(c, w), c],
                           ["w", "p"], ["H", "g", "A", "c"])

    def _eq_step(self, lin: ca.Function) -> ca.Function:
        """(w, p) -> (dw of the QP without bounds, H, g, A, c)."""
        w = ca.MX.sym("w", lin.sparsity_in(0))
        p = ca.MX.sym("p", lin.sparsity_in(1))
        H, g, A, c = lin(w, p)
        n, m = H.size1(), A.size1()
        K = ca.blockcat([[H + KKT_DELTA * ca.DM.eye(n), A.T], [A, -KKT_DELTA * ca.DM.eye(m)]])
        sol = ca.solve(K, ca.vertcat(-g, -c), "ldl")
        return ca.Function("rti_step", [w, p], [sol[:n], H, g, A, c], ["w", "p"], ["dw", "H", "g", "A", "c"])

    def _pack(self, guess_x: np.ndarray, guess_mu: np.ndarray, mu_prev: np.ndarray) -> None:
        w = self._w
        w[self._u_idx] = guess_mu
        w[self._z_idx[:, :NX]] = guess_x[1:]
        if self._rate:
            w[self._z_idx[:, NX:]] = np.vstack([mu_prev, guess_mu[:-1]])

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        start = time.perf_counter()
        p = self._p
        N = self._N
        o = 0
        for part in (params.x0, params.eta_ref, params.mu_ff, params.d, params.mu_prev):
            size = part.size
            p[o:o + size] = part.ravel()
            o += size
        self._pack(np.asarray(guess_x, float), np.asarray(guess_mu, float), params.mu_prev)
        w, dw, lb, ub = self._w, self._dw, self._lb, self._ub
        ok, status, sqp, qp_iters = True, "", 0, 0
        for sqp in range(1, self.max_sqp_iter + 1):
            self._step_eval()
            w_new = w + dw
            if not np.all(np.isfinite(w_new)):
                ok, status = False, "non-finite step"
                break
            if np.any(w_new < lb) or np.any(w_new > ub):
                # a bound binds: the bounded QP, by hpipm
                np.subtract(lb, w, out=self._qp_lb)
                np.subtract(ub, w, out=self._qp_ub)
                np.negative(self._c, out=self._qp_b)
                self._qp_eval()
                self.qp_solves += 1
                stats = self._qp_buf.stats()
                qp_iters += int(stats.get("iter_count", 0))
                step = self._qp_x
                ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(step)))
                if not ok:
                    status = f"hpipm status {stats.get('return_status', '?')}"
                    break
                w_new = w + step
                largest = np.max(np.abs(step))
            else:
                largest = np.max(np.abs(dw))
            w[:] = w_new
            if largest < self.step_tol:
                break
        x = np.vstack([params.x0, w[self._z_idx[:, :NX]]])
        # hpipm's interior point meets the bounds to its tolerance; make them exact
        mu = np.clip(w[self._u_idx], self._lb[self._u_idx], self._ub[self._u_idx])
        if ok:
            status = "Solve_Succeeded" + (f" ({sqp} SQP steps)" if sqp > 1 else "")
        elapsed = time.perf_counter() - start
        return OcpSolution(mu, x, ok, status, sqp, elapsed)
