"""A solver that fails for a while (offboard.faults.FailingSolver): the stack falls back (shifted
plan, then hold) and must resume tracking once the solver works again. In-process, paper scenario."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.commands.solver_option import apply_solver
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.runner import ClosedLoop, RunSettings
from offboard.faults import FailingSolver, install_from_env, parse_solver_fail
from tests.conftest import CONFIG


def fly(solver: str, start: int, count: int, duration: float = 12.0):
    config = apply_solver(load_config(), argparse.Namespace(solver=solver))
    loop = ClosedLoop(
        ControllerKind.ADAPTIVE_MOD, config, load_scenario(CONFIG / "scenarios" / "paper.toml"), RunSettings(duration)
    )
    wrapper = FailingSolver(loop.stack.nmpc.solver, start, count)
    loop.stack.nmpc.solver = wrapper
    while not loop.done:
        loop.step()
    return loop.trace, wrapper


@pytest.mark.slow
@pytest.mark.parametrize("count", [1, 10])
def test_rti_recovers_after_short_failure(count):
    trace, wrapper = fly("rti", 150, count)
    ok = np.asarray(trace.rows["ok"], bool)
    assert wrapper.failed == count
    assert (~ok).sum() == count  # failures only where injected
    fallback = trace.rows["fallback"]
    assert fallback[150] == "shifted" and all(f == "hold" for f in fallback[151 : 150 + count])
    eta, ref = np.asarray(trace.rows["eta"]), np.asarray(trace.rows["eta_ref"])
    err = np.linalg.norm((ref - eta)[:, :3], axis=1)
    assert err[-30:].max() < 0.5  # back on the reference by the end


@pytest.mark.slow
@pytest.mark.parametrize("count", [30, 90])
def test_rti_recovers_after_long_failure(count):
    """1 s and 3 s of failures (zero-velocity hold meanwhile), then the solver succeeds again: an
    earlier QP solver, since replaced, never recovered from the cold guess after >= 20 failures."""
    trace, _ = fly("rti", 150, count)
    ok = np.asarray(trace.rows["ok"], bool)
    assert (~ok).sum() == count and ok[150 + count :].all()


def test_env_hook_parses_and_wraps():
    class Stack:
        class nmpc:
            solver = object()

    logs = []
    assert install_from_env(Stack, logs.append, environ={}) is None
    w = install_from_env(Stack, logs.append, environ={"OFFBOARD_TEST_SOLVER_FAIL": "5:7"})
    assert isinstance(Stack.nmpc.solver, FailingSolver) and (w.start, w.count) == (5, 7)
    assert "TEST FAULT INJECTION" in logs[0]
    for bad in ("5", "a:b", "-1:2", ""):
        if bad:
            with pytest.raises(ValueError):
                parse_solver_fail(bad)
