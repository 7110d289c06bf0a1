"""The tracking optimal control problem (eq. 11), stated once for every solver backend.

Multiple shooting over N intervals of dt, one RK4 step per interval, state
x = [eta; nu], input mu. Per-interval parameters: the reference eta_d (N+1 nodes), the
disturbance d held in the prediction (zero, the observer's estimate held constant as in
eq. 36b, or the truth for the oracle) and the feed-forward mu_ff.

Cost: sum_k 1/2 (e_k' Q e_k + (mu_k - mu_ff_k)' R (mu_k - mu_ff_k) + dmu_k' R_rate dmu_k)
      + 1/2 e_N' Q e_N, with e = eta_d - eta and the yaw error wrapped by atan2.
With cost "paper", mu_ff = 0 and R_rate = 0: exactly eq. (9)-(10).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from offboard.model.forms import coriolis_C, inertia_M, kinematics_J

NX, NU = 8, 4


@dataclass(frozen=True)
class OcpSpec:
    xi: tuple[float, ...]
    offset_ab: tuple[float, float]
    horizon_steps: int
    dt: float
    Q: tuple[float, ...]
    R: tuple[float, ...]
    R_rate: tuple[float, ...]
    mu_max: tuple[float, ...]
    nu_max: tuple[float, ...]

    def continuous_dynamics(self) -> ca.Function:
        x, mu, d = ca.SX.sym("x", NX), ca.SX.sym("mu", NU), ca.SX.sym("d", NU)
        xi = [float(v) for v in self.xi]
        nu = x[4:]
        M_inv = np.linalg.inv(inertia_M(np.asarray(xi), self.offset_ab))
        nu_dot = ca.mtimes(ca.DM(M_inv), mu + d - ca.mtimes(coriolis_C(xi, nu, self.offset_ab), nu))
        eta_dot = ca.mtimes(kinematics_J(x[3], self.offset_ab), nu)
        return ca.Function("f", [x, mu, d], [ca.vertcat(eta_dot, nu_dot)], ["x", "mu", "d"], ["x_dot"])

    def discrete_dynamics(self) -> ca.Function:
        """One RK4 step of dt with mu and d held."""
        f = self.continuous_dynamics()
        x, mu, d = ca.SX.sym("x", NX), ca.SX.sym("mu", NU), ca.SX.sym("d", NU)
        h = self.dt
        k1 = f(x, mu, d)
        k2 = f(x + h / 2 * k1, mu, d)
        k3 = f(x + h / 2 * k2, mu, d)
        k4 = f(x + h * k3, mu, d)
        return ca.Function("F", [x, mu, d], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], ["x", "mu", "d"], ["x_next"])

    @staticmethod
    def tracking_error(x, eta_d):
        """e = eta_d - eta with the yaw error wrapped to (-pi, pi] (smooth away from +-pi)."""
        e_psi = ca.atan2(ca.sin(eta_d[3] - x[3]), ca.cos(eta_d[3] - x[3]))
        return ca.vertcat(eta_d[:3] - x[:3], e_psi)

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lbx, ubx) for states at nodes 1..N (eta free, nu bounded) and (lbu, ubu)."""
        x_hi = np.concatenate([np.full(4, np.inf), self.nu_max])
        u_hi = np.asarray(self.mu_max, float)
        return -x_hi, x_hi, -u_hi, u_hi


@dataclass
class OcpParams:
    """Everything a solve needs besides the warm start; arrays in the model frames."""

    x0: np.ndarray  # (8,)
    eta_ref: np.ndarray  # (N+1, 4), yaw unwrapped near x0's yaw
    mu_ff: np.ndarray  # (N, 4), zeros for the paper's cost
    d: np.ndarray  # (N, 4), disturbance held in the prediction
    mu_prev: np.ndarray  # (4,), the command sent last period (for the rate penalty)


@dataclass
class OcpSolution:
    mu: np.ndarray  # (N, 4)
    x: np.ndarray  # (N+1, 8)
    ok: bool
    status: str
    iterations: int
    solve_s: float


@runtime_checkable
class OcpSolver(Protocol):
    """A backend: built once from an OcpSpec, then solve() per control period.

    Optional, read with getattr where present: build_info (how the backend was built, e.g.
    whether it is compiled), parts_ms (the last solve's time per part), qp_stats (counters)."""

    name: str

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution: ...
