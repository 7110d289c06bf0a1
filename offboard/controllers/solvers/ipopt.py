"""IPOPT through CasADi on the multiple-shooting NLP, as in the paper.

Only the input bounds are hard (as in `RtiSolver`): when the velocity bounds make the
problem infeasible (the vehicle already faster than nu_max, or pushed beyond what mu_max
can hold), it is solved again without them and the status says "state bounds relaxed"."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU, NX, OcpParams, OcpSolution, OcpSpec


class IpoptSolver:
    name = "ipopt"

    def __init__(self, spec: OcpSpec, max_iter: int = 100, tol: float = 1e-6):
        self.spec = spec
        N = spec.horizon_steps
        F = spec.discrete_dynamics()
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        x0 = ca.SX.sym("x0", NX)
        ref = ca.SX.sym("ref", 4, N + 1)
        uff = ca.SX.sym("uff", NU, N)
        dist = ca.SX.sym("d", NU, N)
        u_prev = ca.SX.sym("u_prev", NU)
        Q, R, Rr = (ca.DM(np.diag(w)) for w in (spec.Q, spec.R, spec.R_rate))
        cost = 0
        g = [X[:, 0] - x0]
        for k in range(N):
            e = spec.tracking_error(X[:, k], ref[:, k])
            du = U[:, k] - (u_prev if k == 0 else U[:, k - 1])
            dev = U[:, k] - uff[:, k]
            cost += 0.5 * (ca.bilin(Q, e, e) + ca.bilin(R, dev, dev) + ca.bilin(Rr, du, du))
            g.append(X[:, k + 1] - F(X[:, k], U[:, k], dist[:, k]))
        e_N = spec.tracking_error(X[:, N], ref[:, N])
        cost += 0.5 * ca.bilin(Q, e_N, e_N)
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        p = ca.vertcat(x0, ca.vec(ref), ca.vec(uff), ca.vec(dist), u_prev)
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": tol,
        }
        self._solver = ca.nlpsol("nmpc", "ipopt", {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g)}, opts)
        lbx_s, ubx_s, lbu, ubu = spec.bounds()
        lbx = np.tile(lbx_s, (N + 1, 1))
        ubx = np.tile(ubx_s, (N + 1, 1))
        lbx[0, 4:], ubx[0, 4:] = -np.inf, np.inf  # the measured initial state is what it is
        self._lbw = np.concatenate([lbx.ravel(), np.tile(lbu, N)])
        self._ubw = np.concatenate([ubx.ravel(), np.tile(ubu, N)])
        n_x = NX * (N + 1)  # the same without the state bounds
        self._lbw_u = np.concatenate([np.full(n_x, -np.inf), self._lbw[n_x:]])
        self._ubw_u = np.concatenate([np.full(n_x, np.inf), self._ubw[n_x:]])
        self._ng = NX * (N + 1)
        self._N = N

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        N = self._N
        p = np.concatenate([params.x0, params.eta_ref.ravel(), params.mu_ff.ravel(), params.d.ravel(), params.mu_prev])
        w0 = np.concatenate([guess_x.ravel(), guess_mu.ravel()])
        start = time.perf_counter()
        sol = self._solver(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=0, ubg=0)
        stats = self._solver.stats()
        w = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        status, iters = str(stats.get("return_status", "")), int(stats.get("iter_count", -1))
        if not ok and status == "Infeasible_Problem_Detected":
            sol = self._solver(x0=w0, p=p, lbx=self._lbw_u, ubx=self._ubw_u, lbg=0, ubg=0)
            stats = self._solver.stats()
            w = np.asarray(sol["x"]).ravel()
            ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
            status = f"{stats.get('return_status', '')}; state bounds relaxed ({status})"
            iters += int(stats.get("iter_count", -1))
        elapsed = time.perf_counter() - start
        x = w[: NX * (N + 1)].reshape(N + 1, NX)
        mu = w[NX * (N + 1) :].reshape(N, NU)
        return OcpSolution(mu, x, ok, status, iters, elapsed)
