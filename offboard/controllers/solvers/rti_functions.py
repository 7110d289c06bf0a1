"""The RTI's CasADi Functions: the Gauss-Newton linearisation and the KKT solves of its QP.

Pure constructors of (spec, layout): each returns a `ca.Function`, which `RtiSolver`
evaluates as it is or compiled (`codegen.py`). Why Gauss-Newton: the cost is a sum of
squares 1/2 |r(w)|^2, so J_r' J_r is a positive semi-definite Hessian that needs no second
derivatives. `bind` gives a Function a buffer over numpy arrays: a plain call converts every
argument and costs more than the computation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU, NX, OcpSpec
from offboard.controllers.solvers.rti_layout import RtiLayout

# Regularisation of the KKT matrix [[H + d_p I, A'], [A, -d_d I]]: quasi-definite, so a
# sparse LDL' without pivoting exists for any ordering. d_p is a proximal term on the step
# (Levenberg-Marquardt: the SQP fixed point is unchanged; H is singular on nu without it);
# d_d leaves a dynamics gap of d_d times the multiplier. Smaller values lose accuracy in the
# LDL' without pivoting; these keep its step close to a dense solve's.
# The bounded QP is the same QP: HPIPM gets H + d_p I too.
KKT_PRIMAL = 1e-4
KKT_DUAL = 1e-7
# What a bounded step must meet to be used: the linearised dynamics (absolute gap).
GAP_TOL = 1e-6


def bind(fn: ca.Function, args, results):
    """A buffer for `fn` reading `args` and writing `results` (numpy arrays, in place):
    (buffer, evaluate), where evaluate() runs `fn` on the arrays' current values."""
    buf, evaluate = fn.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(results):
        buf.set_res(i, memoryview(a))
    buf._keep = (args, results)  # the buffer holds raw pointers into these
    return buf, evaluate


def stage_terms(spec: OcpSpec, layout: RtiLayout, x, u, u_before, z_next, ref, uff, dist):
    """Stage k's least-squares residuals and its dynamics gap (the OCP of eq. 11, one
    interval): x = x_k, u = u_k, u_before = u_{k-1} (None without a rate penalty)."""
    Lq, Lr, Lrr = (ca.DM(np.sqrt(np.asarray(v, float))) for v in (spec.Q, spec.R, spec.R_rate))
    residuals = [Lq * spec.tracking_error(x, ref), Lr * (u - uff)]
    if layout.rate:
        residuals.append(Lrr * (u - u_before))
    x_next = spec.discrete_dynamics()(x, u, dist)
    gap = (ca.vertcat(x_next, u) if layout.rate else x_next) - z_next
    return ca.vertcat(*residuals), gap


def terminal_terms(spec: OcpSpec, x, ref):
    """The terminal state's least-squares residuals."""
    return ca.DM(np.sqrt(np.asarray(spec.Q, float))) * spec.tracking_error(x, ref)


def linearisation_whole(spec: OcpSpec, layout: RtiLayout) -> ca.Function:
    """(w, p) -> (H = J_r' J_r, g = J_r' r, A = dc/dw, c): the Gauss-Newton QP data, as one
    expression over the whole horizon. Interpreted, CasADi's SX machine runs it faster than
    the staged map of `linearisation` (the same values, tested)."""
    N = layout.N
    w, p = ca.SX.sym("w", layout.n), ca.SX.sym("p", layout.n_p)
    x0, ref, uff, dist, u_prev = layout.split_p(p)
    u = [w[layout.u_idx[k].tolist()] for k in range(N)]
    z = [w[layout.z_idx[k].tolist()] for k in range(N)]  # z[k] is z_{k+1}
    residuals, gaps = [], []
    x_k, u_before = x0, u_prev
    for k in range(N):
        r_k, c_k = stage_terms(spec, layout, x_k, u[k], u_before, z[k], ref[:, k], uff[:, k], dist[:, k])
        residuals.append(r_k)
        gaps.append(c_k)
        x_k, u_before = z[k][:NX], (z[k][NX:] if layout.rate else None)
    residuals.append(terminal_terms(spec, x_k, ref[:, N]))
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


def linearisation(spec: OcpSpec, layout: RtiLayout) -> ca.Function:
    """(w, p) -> (H, g, A, c), the same as `linearisation_whole`, as one stage's Function
    called N times in a loop (a map): compiled, its code stays small instead of straight-line
    code over the whole horizon, which is slow to fetch when the period starts with cold caches.

    Stage k's own variables y_k = [z_k; u_k] (z_0 = [x0; u_prev] is a parameter) are
    contiguous in w, and every residual and gap of stage k depends on y_k and z_{k+1}
    only, so H is block-diagonal in the y_k and A's rows of stage k are [dc_k/dy_k, -I]."""
    N, nz, NUk = layout.N, layout.nz, NU
    y = ca.SX.sym("y", nz + NUk)
    z_next = ca.SX.sym("z_next", nz)
    ref, uff, dist = ca.SX.sym("ref", 4), ca.SX.sym("uff", NUk), ca.SX.sym("d", NUk)
    zk, uk = y[:nz], y[nz:]
    r_k, c_k = stage_terms(spec, layout, zk[:NX], uk, zk[NX:] if layout.rate else None, z_next, ref, uff, dist)
    Jr = ca.jacobian(r_k, y)
    stage = ca.Function(
        "rti_stage",
        [y, z_next, ref, uff, dist],
        [ca.mtimes(Jr.T, Jr), ca.densify(ca.mtimes(Jr.T, r_k)), ca.jacobian(c_k, y), ca.densify(c_k)],
    )
    zN, refN = ca.SX.sym("zN", nz), ca.SX.sym("refN", 4)
    rN = terminal_terms(spec, zN[:NX], refN)
    JN = ca.jacobian(rN, zN)
    terminal = ca.Function("rti_terminal", [zN, refN], [ca.mtimes(JN.T, JN), ca.densify(ca.mtimes(JN.T, rN))])

    w, p = ca.MX.sym("w", layout.n), ca.MX.sym("p", layout.n_p)
    x0, ref_all, uff_all, dist_all, u_prev = layout.split_p(p)
    st = NUk + nz
    W = ca.reshape(w, st, N)  # column k: [u_k; z_{k+1}]
    U, Z = W[:NUk, :], W[NUk:, :]
    z0 = ca.vertcat(x0, u_prev) if layout.rate else x0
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
        rows.append(ca.horzcat(ca.MX(nz, first), jac, -ca.MX.eye(nz), ca.MX(nz, layout.n - last)))
    return ca.Function(
        "rti_linearisation",
        [w, p],
        [ca.diagcat(*blocks), ca.vertcat(*grads), ca.vertcat(*rows), ca.vec(c_all)],
        ["w", "p"],
        ["H", "g", "A", "c"],
    )


def _qp_data_symbols(lin: ca.Function):
    """MX symbols with the patterns of the linearisation's outputs (H, g, A, c)."""
    return tuple(ca.MX.sym(name, lin.sparsity_out(i)) for i, name in enumerate("HgAc"))


def kkt_solve(lin: ca.Function) -> ca.Function:
    """(H, g, A, c) -> dw: the QP step without its bounds, from the regularised KKT system."""
    H, g, A, c = _qp_data_symbols(lin)
    n, m = H.size1(), A.size1()
    K = ca.blockcat([[H + KKT_PRIMAL * ca.DM.eye(n), A.T], [A, -KKT_DUAL * ca.DM.eye(m)]])
    dw = ca.solve(K, ca.vertcat(-g, -c), "ldl")[:n]
    return ca.Function("rti_kkt", [H, g, A, c], [dw], ["H", "g", "A", "c"], ["dw"])


def kkt_fixed_solve(lin: ca.Function) -> ca.Function:
    """(H, g, A, c, fixed, at, lam0) -> (dw, z, lam): the QP step with the steps where
    `fixed` is 1 held at `at`, the bounds' multipliers z = -(H dw + g + A' lam) there (0
    elsewhere) and the dynamics' multipliers lam.

    The fixed steps are eliminated in place (their rows and columns of the KKT matrix
    replaced by the identity), so the matrix keeps the unbounded step's pattern and its
    LDL' the same cost; H carries the same proximal term as the unbounded step's. The
    dual regularisation leaves a dynamics gap KKT_DUAL * lam; given lam0 = the lam of a
    solve with the same sets, the gap of the next shrinks by KKT_DUAL times (a proximal
    step on the multipliers: its fixed point meets the dynamics exactly)."""
    H, g, A, c = _qp_data_symbols(lin)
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


def gap_function(A_sp: ca.Sparsity) -> ca.Function:
    """(A, c, dw) -> |A dw + c|_inf: how far a step breaks the linearised dynamics."""
    n = A_sp.size2()
    A_sym, c_sym, dw_sym = ca.MX.sym("A", A_sp), ca.MX.sym("c", A_sp.size1()), ca.MX.sym("dw", n)
    return ca.Function("rti_gap", [A_sym, c_sym, dw_sym], [ca.norm_inf(ca.mtimes(A_sym, dw_sym) + c_sym)])
