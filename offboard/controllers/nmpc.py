"""NMPC around any OcpSolver: warm start from the shifted previous plan, and a safe
fallback when a solve fails (the shifted previous plan once, then hold).

The warm start's yaw follows the measured yaw across +-pi: a vehicle reports yaw wrapped
to (-pi, pi], so when it crosses the wrap the shifted plan is re-wrapped by the same 2 pi
(otherwise the first SQP step has to close a 2 pi gap in the dynamics)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from offboard.controllers.ocp import NU, NX, OcpParams, OcpSolver, OcpSpec


def _all_finite(*arrays: np.ndarray) -> bool:
    """No NaN or inf in any: their sum is finite (inf - inf is NaN; only a sum beyond 1e308
    of finite values would be refused as well, which no command or state reaches)."""
    return math.isfinite(sum(float(a.sum()) for a in arrays))


class Fallback(enum.Enum):
    NONE = "none"  # the fresh solution is used
    SHIFTED = "shifted"  # solve failed: next input of the previous plan
    HOLD = "hold"  # failed again (or no plan yet): zero command


@dataclass(frozen=True)
class NmpcOutput:
    mu: np.ndarray  # first input to apply (4,)
    plan_x: np.ndarray  # predicted states (N+1, 8)
    ok: bool
    fallback: Fallback
    status: str
    iterations: int
    solve_ms: float


class Nmpc:
    def __init__(self, spec: OcpSpec, solver: OcpSolver):
        self.spec = spec
        self.solver = solver
        self.N = spec.horizon_steps
        self._mu_max = np.asarray(spec.mu_max, float)
        self.reset()

    def reset(self) -> None:
        self._plan_x: np.ndarray | None = None
        self._plan_mu: np.ndarray | None = None
        self._failures_in_row = 0

    def planned_inputs(self) -> np.ndarray | None:
        """The last plan's inputs (N, 4); index 0 was sent last period."""
        return None if self._plan_mu is None else self._plan_mu.copy()

    def _guess(self, x0: np.ndarray):
        if self._plan_x is None:
            return np.tile(x0, (self.N + 1, 1)), np.zeros((self.N, NU))
        gx, gu = np.empty_like(self._plan_x), np.empty_like(self._plan_mu)
        gx[:-1], gx[-1] = self._plan_x[1:], self._plan_x[-1]
        gu[:-1], gu[-1] = self._plan_mu[1:], self._plan_mu[-1]
        turns = round((float(x0[3]) - float(gx[0, 3])) / (2 * math.pi))  # half to even, as np.round
        if turns:
            gx[:, 3] += 2 * math.pi * turns
        gx[0] = x0
        return gx, gu

    def step(self, params: OcpParams) -> NmpcOutput:
        if not _all_finite(params.x0, params.eta_ref, params.mu_ff, params.d, params.mu_prev):
            return self._fail("non-finite input", 0, 0.0)
        guess_x, guess_mu = self._guess(params.x0)
        sol = self.solver.solve(params, guess_x, guess_mu)
        if not sol.ok or not np.all(np.isfinite(sol.mu)):
            return self._fail(sol.status or "solver failed", sol.iterations, sol.solve_s * 1e3)
        self._failures_in_row = 0
        self._plan_x, self._plan_mu = sol.x, sol.mu
        mu = np.clip(sol.mu[0], -self._mu_max, self._mu_max)
        return NmpcOutput(mu, sol.x, True, Fallback.NONE, sol.status, sol.iterations, sol.solve_s * 1e3)

    def _fail(self, status: str, iterations: int, solve_ms: float) -> NmpcOutput:
        self._failures_in_row += 1
        if self._failures_in_row == 1 and self._plan_mu is not None:
            mu = np.clip(self._plan_mu[1], -self._mu_max, self._mu_max)
            self._plan_x = np.vstack([self._plan_x[1:], self._plan_x[-1:]])
            self._plan_mu = np.vstack([self._plan_mu[1:], self._plan_mu[-1:]])
            return NmpcOutput(mu, self._plan_x, False, Fallback.SHIFTED, status, iterations, solve_ms)
        self._plan_x = self._plan_mu = None
        return NmpcOutput(
            np.zeros(NU), np.full((self.N + 1, NX), np.nan), False, Fallback.HOLD, status, iterations, solve_ms
        )
