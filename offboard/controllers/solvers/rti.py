"""Real-time iteration: one Gauss-Newton SQP step per period on the paper's OCP.

The same multiple-shooting problem as `IpoptSolver` (same cost, same RK4 step, same
yaw wrap, same bounds), linearised at the warm start (the shifted previous plan) and
solved as one QP per period (Diehl's real-time iteration), instead of IPOPT to convergence.

Why Gauss-Newton: the cost is a sum of squares 1/2 |r(w)|^2, so J_r' J_r is a positive
semi-definite Hessian that needs no second derivatives.

The QP: bounds rarely bind on the paper's flight, so its step without bounds (one sparse
LDL' of the KKT matrix, compiled) comes first; only when that step violates a bound does
hpipm (a Riccati interior point for stage-structured QPs) solve the bounded QP. Both give
the same QP solution whenever the first is feasible.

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
# hpipm replaces infinite bounds (here: on eta) by this; its default 1e8 stalls the interior
# point on this problem (50+ iterations), 1e4 m/rad is never reached by a step.
HPIPM_INF = 1e4


class RtiSolver:
    """Gauss-Newton RTI: each step's QP by sparse LDL' when no bound binds, else by hpipm.

    Each SQP step solves the QP first without its bounds (one sparse LDL' of the KKT
    matrix). If that step meets every bound it is the QP's solution (the QP is convex);
    otherwise hpipm solves the bounded QP. Either way the plan meets the bounds.

    max_sqp_iter: SQP steps per solve (1 is the real-time iteration; more iterate to a
    local solution of the same NLP, which tests use to compare with IPOPT).
    step_tol: stop early when the largest step component falls below it.
    jit: compile the linearisation and the KKT solve to C (cached; see `build_info`).
    """

    name = "rti"

    def __init__(self, spec: OcpSpec, max_sqp_iter: int = 1, step_tol: float = 1e-8,
                 qp_iter_max: int = 100, jit: bool = False,
                 cache_dir=None):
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
        opts = {"N": N, "nx": [0] + [nz] * N, "nu": [NU] * N + [0], "ng": [0] * (N + 1),
                "print_time": False, "error_on_fail": False, "inf": HPIPM_INF,
                "hpipm": {"mode": "speed_abs", "iter_max": qp_iter_max}}
        self._qp = ca.conic("rti_qp", "hpipm", {"h": H_sp, "a": A_sp}, opts)
        self.build_info["build_s"] = round(time.perf_counter() - started, 3)

        # zero-copy evaluation: the Functions read and write these arrays in place
        m = A_sp.size1()
        self._w, self._p = np.zeros(n), np.zeros(lin.nnz_in(1))
        self._H, self._g = np.zeros(H_sp.nnz()), np.zeros(n)
        self._A, self._c = np.zeros(A_sp.nnz()), np.zeros(m)
        self._dw = np.zeros(n)
        self._lin_buf, self._lin_eval = self._bind(lin_c, (self._w, self._p),
                                                   (self._H, self._g, self._A, self._c))
        self._kkt_buf, self._kkt_eval = self._bind(kkt, (self._H, self._g, self._A, self._c), (self._dw,))
        self._qp_lb, self._qp_ub, self._qp_b = np.zeros(n), np.zeros(n), np.zeros(m)
        self._qp_x = np.zeros(n)
        # hpipm's buffer needs every input and output bound (null pointers crash it)
        self._qp_buf, self._qp_eval = self._bind(
            self._qp, (self._H, self._g, self._A, self._qp_b, self._qp_b, self._qp_lb, self._qp_ub,
                       np.zeros(n), np.zeros(n), np.zeros(m), np.zeros(0), np.zeros(0)),
            [self._qp_x] + [np.zeros(self._qp.nnz_out(i)) for i in range(1, self._qp.n_out())])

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
        self.qp_stats = {"hpipm": 0, "hpipm_iter": 0}   # QPs where a bound bound, and their iterations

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
                           [ca.mtimes(J.T, J), ca.mtimes(J.T, r), ca.jacobian(c, w), c],
                           ["w", "p"], ["H", "g", "A", "c"])

    def _kkt_solve(self, lin: ca.Function) -> ca.Function:
        """(H, g, A, c) -> dw: the QP step without its bounds, by a sparse LDL' of the KKT matrix."""
        H = ca.MX.sym("H", lin.sparsity_out(0))
        g = ca.MX.sym("g", lin.sparsity_out(1))
        A = ca.MX.sym("A", lin.sparsity_out(2))
        c = ca.MX.sym("c", lin.sparsity_out(3))
        n, m = H.size1(), A.size1()
        K = ca.blockcat([[H + KKT_DELTA * ca.DM.eye(n), A.T], [A, -KKT_DELTA * ca.DM.eye(m)]])
        sol = ca.solve(K, ca.vertcat(-g, -c), "ldl")
        return ca.Function("rti_kkt", [H, g, A, c], [sol[:n]], ["H", "g", "A", "c"], ["dw"])

    def _qp_step(self, w: np.ndarray) -> tuple[bool, str]:
        """Solve the linearised QP at w into self._dw; (ok, status)."""
        dw = self._dw
        self._kkt_eval()
        lo, hi = self._qp_lb, self._qp_ub
        np.subtract(self._lb, w, out=lo)
        np.subtract(self._ub, w, out=hi)
        if np.all(dw >= lo) and np.all(dw <= hi):
            return True, ""
        # a bound binds: the bounded QP, by hpipm
        self.qp_stats["hpipm"] += 1
        np.negative(self._c, out=self._qp_b)
        self._qp_eval()
        stats = self._qp_buf.stats()
        self.qp_stats["hpipm_iter"] += int(stats.get("iter_count", 0))
        if not (stats.get("success", False) and np.all(np.isfinite(self._qp_x))):
            return False, f"hpipm status {stats.get('return_status', '?')}"
        np.clip(self._qp_x, lo, hi, out=dw)   # interior point: inside the bounds to its tolerance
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
            if np.max(np.abs(dw)) < self.step_tol:
                break
        W = w.reshape(self._N, NU + self._nz)
        x = np.empty((self._N + 1, NX))
        x[0] = params.x0
        x[1:] = W[:, NU:NU + NX]
        # hpipm's interior point meets the bounds to its tolerance; make them exact
        mu = np.clip(W[:, :NU], -self._mu_max, self._mu_max)
        if ok:
            status = "Solve_Succeeded" + (f" ({sqp} SQP steps)" if sqp > 1 else "")
        return OcpSolution(mu, x, ok, status, sqp, time.perf_counter() - start)
