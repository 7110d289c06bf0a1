"""Where the RTI's decision variables and parameters sit in its vectors, and their bounds.

Decision variables are stage-ordered, w = [u_0, z_1, u_1, z_2, ..., u_{N-1}, z_N];
x_0 is the measured state (a parameter, so stage 0 has no state). With a rate penalty
(R_rate != 0) the state is augmented, z_k = [x_k; u_{k-1}], so the penalty on
u_k - u_{k-1} stays stage-wise (the Hessian block-diagonal); without one z_k = x_k.
This is HPIPM's OCP layout with nx_0 = 0, and the rows of the dynamics Jacobian are
[B_0 -I; A_1 B_1 -I; ...] in stage order, as it requires.

The parameters are p = [x0, vec(eta_d), vec(mu_ff), vec(d), mu_prev].
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from offboard.controllers.ocp import NU, NX, OcpParams, OcpSpec


class RtiLayout:
    """The index arithmetic of one OCP: sizes, the stage layout of w and p, the bounds on w.

    N: stages; rate: whether the state carries u_{k-1}; nz: the size of z_k; stage: the size of
    one stage's [u_k, z_{k+1}]; n: the size of w; n_p: the size of p; u_idx / z_idx: (N, NU) and
    (N, nz) indices of u_k and z_{k+1} in w; lb / ub: the bounds on w; state_bounded: which
    entries of w are bounded states (the velocity bounds, the ones that may be relaxed); mu_max:
    the input bound the returned plan is clipped to."""

    def __init__(self, spec: OcpSpec):
        N = self.N = spec.horizon_steps
        self.rate = bool(np.any(np.asarray(spec.R_rate, float) > 0))
        nz = self.nz = NX + (NU if self.rate else 0)
        stage = self.stage = NU + nz
        n = self.n = N * stage
        self.u_idx = np.array([[k * stage + i for i in range(NU)] for k in range(N)])
        self.z_idx = np.array([[k * stage + NU + i for i in range(nz)] for k in range(N)])  # z_1..z_N
        self.n_p = NX + 4 * (N + 1) + 2 * NU * N + NU

        lbx_s, ubx_s, lbu, ubu = spec.bounds()
        lb, ub = np.empty(n), np.empty(n)
        for k in range(N):
            lb[self.u_idx[k]], ub[self.u_idx[k]] = lbu, ubu
            lb[self.z_idx[k, :NX]], ub[self.z_idx[k, :NX]] = lbx_s, ubx_s
            if self.rate:
                lb[self.z_idx[k, NX:]], ub[self.z_idx[k, NX:]] = -np.inf, np.inf
        self.lb, self.ub = lb, ub
        self.state_bounded = np.isin(np.arange(n), self.z_idx.ravel()) & np.isfinite(ub)
        self.mu_max = np.asarray(spec.mu_max, float)

    def split_p(self, p):
        """The symbolic p as (x0, eta_ref (4, N+1), mu_ff (NU, N), d (NU, N), mu_prev)."""
        N, o = self.N, 0
        parts = []
        for rows, cols in ((NX, 1), (4, N + 1), (NU, N), (NU, N), (NU, 1)):
            parts.append(ca.reshape(p[o : o + rows * cols], rows, cols))
            o += rows * cols
        return parts

    @staticmethod
    def pack_params(p: np.ndarray, params: OcpParams) -> None:
        """Write `params` into p in place."""
        o = 0
        for part in (params.x0, params.eta_ref, params.mu_ff, params.d, params.mu_prev):
            p[o : o + part.size] = part.ravel()
            o += part.size

    def pack_plan(self, w: np.ndarray, guess_x: np.ndarray, guess_mu: np.ndarray, mu_prev: np.ndarray) -> None:
        """Write the warm start (a plan of N+1 states and N inputs) into w in place."""
        W = w.reshape(self.N, self.stage)  # a view: one row per stage [u_k, z_k+1]
        W[:, :NU] = guess_mu
        W[:, NU : NU + NX] = guess_x[1:]
        if self.rate:
            W[0, NU + NX :] = mu_prev
            W[1:, NU + NX :] = guess_mu[:-1]

    def plan(self, w: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mu (N, NU) clipped to mu_max, x (N+1, NX) from x0) read from w."""
        W = w.reshape(self.N, self.stage)
        x = np.empty((self.N + 1, NX))
        x[0] = x0
        x[1:] = W[:, NU : NU + NX]
        mu = np.clip(W[:, :NU], -self.mu_max, self.mu_max)
        return mu, x

    def input_steps(self, dw: np.ndarray) -> np.ndarray:
        """A view of the inputs' entries of a step dw (laid out as w), shape (N, NU)."""
        return dw.reshape(self.N, self.stage)[:, :NU]

    def shift_flags(self, flags: np.ndarray) -> np.ndarray:
        """Per-entry flags on w one stage on (the warm start shifts the plan so); the last
        stage keeps its own."""
        st = self.stage
        shifted = np.empty_like(flags)
        shifted[:-st], shifted[-st:] = flags[st:], flags[-st:]
        return shifted

    def shift_dynamics_rows(self, lam: np.ndarray) -> None:
        """Per-row values of the dynamics (nz rows per stage) one stage on, in place."""
        nz = self.nz
        lam[:-nz], lam[-nz:] = lam[nz:].copy(), lam[-nz:].copy()
