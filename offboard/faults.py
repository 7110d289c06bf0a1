"""Test-only fault injection for `offboard run`, switched on by environment variables.

    OFFBOARD_TEST_SOLVER_FAIL=START:COUNT   solver calls START .. START+COUNT-1 (0 = the first
                                            tracking step) return a failed solution, as a
                                            diverged or timed-out solver would
    OFFBOARD_TEST_RAISE=K                   the K-th tracking step (0 = the first) raises inside the
                                            control stack, as a bug would: the loop must hold

Nothing here runs unless the variable is set; `offboard run` logs a warning when it is, so a
flight with injected faults can never pass for a normal one.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

from offboard.controllers.contract import ControlStackLike, StackWrapper
from offboard.controllers.ocp import OcpParams, OcpSolution, OcpSolver
from offboard.controllers.stack import ControlStack, ControlStep

SOLVER_FAIL_ENV = "OFFBOARD_TEST_SOLVER_FAIL"
RAISE_ENV = "OFFBOARD_TEST_RAISE"


class InjectedFault(RuntimeError):
    """The exception OFFBOARD_TEST_RAISE throws from inside the stack."""


class RaisingStack(StackWrapper):
    """Wraps a control stack; its step number `at` raises InjectedFault (and every later one)."""

    def __init__(self, inner: ControlStackLike, at: int):
        super().__init__(inner)
        self.at = at
        self.calls = 0

    def step(self, t, eta, nu, state_age_s=0.0) -> ControlStep:
        k = self.calls
        self.calls += 1
        if k >= self.at:
            raise InjectedFault(f"injected fault (test) at tracking step {k} ({RAISE_ENV})")
        return self.inner.step(t, eta, nu, state_age_s)


class FailingSolver:
    """Wraps an OcpSolver; calls in [start, start + count) report failure (ok False, NaN plan).

    Keeps `OcpSolver` and forwards the optional members callers read with getattr (build_info,
    parts_ms, qp_stats): each raises AttributeError as the inner solver does if it has none."""

    def __init__(self, inner: OcpSolver, start: int, count: int):
        if start < 0 or count < 0:
            raise ValueError(f"{SOLVER_FAIL_ENV}: START and COUNT must be >= 0")
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__) + "+injected-failures"
        self.start, self.count = start, count
        self.calls = self.failed = 0

    def solve(self, params: OcpParams, guess_x: np.ndarray, guess_mu: np.ndarray) -> OcpSolution:
        sol = self.inner.solve(params, guess_x, guess_mu)
        k = self.calls
        self.calls += 1
        if self.start <= k < self.start + self.count:
            self.failed += 1
            return replace(sol, ok=False, status="injected failure (test)", mu=sol.mu * float("nan"))
        return sol

    @property
    def build_info(self) -> dict:
        return self.inner.build_info

    @property
    def parts_ms(self) -> dict[str, float]:
        return self.inner.parts_ms

    @property
    def qp_stats(self) -> dict:
        return self.inner.qp_stats


def parse_solver_fail(text: str) -> tuple[int, int]:
    start, sep, count = text.partition(":")
    if not sep or not start.strip().isdigit() or not count.strip().isdigit():
        raise ValueError(f"{SOLVER_FAIL_ENV}={text!r}: expected START:COUNT (solver calls)")
    return int(start), int(count)


def install_from_env(stack: ControlStack, log, environ=os.environ) -> FailingSolver | None:
    """Wrap `stack.nmpc.solver` when OFFBOARD_TEST_SOLVER_FAIL is set; returns the wrapper."""
    text = environ.get(SOLVER_FAIL_ENV)
    if not text:
        return None
    start, count = parse_solver_fail(text)
    wrapper = FailingSolver(stack.nmpc.solver, start, count)
    stack.nmpc.solver = wrapper
    log(f"warning: TEST FAULT INJECTION: solver calls {start}..{start + count - 1} will fail ({SOLVER_FAIL_ENV})")
    return wrapper


def wrap_stack_from_env(stack: ControlStackLike, log, environ=os.environ) -> ControlStackLike:
    """`stack`, or a RaisingStack around it when OFFBOARD_TEST_RAISE=K is set."""
    text = environ.get(RAISE_ENV)
    if not text:
        return stack
    if not text.strip().isdigit():
        raise ValueError(f"{RAISE_ENV}={text!r}: expected K, the tracking step that raises")
    log(f"warning: TEST FAULT INJECTION: tracking step {int(text)} will raise ({RAISE_ENV})")
    return RaisingStack(stack, int(text))
