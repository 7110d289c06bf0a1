"""The control stack's contract (controllers/contract.py) held at run time by the stack `offboard
run` flies: built by run.py's own `_build_stack` with both test faults switched on, every layer
(RaisingStack -> BiasCorrectedStack -> GuardedStack -> ControlStack) keeps ControlStackLike, each
member with the kind and signature the Protocol declares, and the solver wrapper (FailingSolver)
keeps OcpSolver. No wrapper forwards by __getattr__: what the loop may use is what is listed."""

from __future__ import annotations

import inspect
import typing
from dataclasses import replace

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.commands.run import _build_stack
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack, ControlStackLike, ControlStep, OcpSolver
from offboard.controllers.guard import GuardedStack
from offboard.controllers.velocity_bias import BiasCorrectedStack
from offboard.faults import RAISE_ENV, SOLVER_FAIL_ENV, FailingSolver, InjectedFault, RaisingStack
from offboard.progress import Progress
from tests.conftest import CONFIG


def _protocol_members(protocol) -> dict[str, object]:
    """The members a Protocol declares itself (properties, methods and annotated fields)."""
    own = {name: value for name, value in vars(protocol).items() if not name.startswith("_")}
    for name in getattr(protocol, "__annotations__", {}):
        own.setdefault(name, None)
    return own


def _assert_keeps(obj, protocol) -> None:
    assert isinstance(obj, protocol), f"{type(obj).__name__} is not a {protocol.__name__}"
    for name, declared in _protocol_members(protocol).items():
        where = f"{type(obj).__name__}.{name}"
        assert hasattr(obj, name), f"{where} missing"
        value = getattr(obj, name)
        if isinstance(declared, property):  # a value: of the type the property returns
            want = typing.get_type_hints(declared.fget)["return"]
            assert isinstance(value, want), f"{where} = {value!r} is not {want}"
        elif callable(declared):  # a method: same parameters, kinds and defaults
            assert callable(value), f"{where} is not callable"
            have = list(inspect.signature(value).parameters.values())
            need = list(inspect.signature(declared).parameters.values())[1:]  # without self
            assert [(p.name, p.kind, p.default) for p in have] == [(p.name, p.kind, p.default) for p in need], where
        else:  # an annotated field
            want = typing.get_type_hints(protocol)[name]
            assert isinstance(value, want), f"{where} = {value!r} is not {want}"


@pytest.fixture
def flown_stack(monkeypatch):
    """The stack as `offboard run` builds it, with every wrapper in play."""
    monkeypatch.setenv(SOLVER_FAIL_ENV, "2:1")
    monkeypatch.setenv(RAISE_ENV, "3")
    config = load_config(CONFIG / "m100.toml")
    config = replace(config, controller=replace(config.controller, solver="rti", velocity_bias_tau_s=0.5))
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    logs: list[str] = []
    stack, injected = _build_stack(ControllerKind.ADAPTIVE_MOD, config, scenario, logs.append, Progress(False))
    return stack, injected, scenario


def _layers(stack) -> list:
    out = [stack]
    while hasattr(out[-1], "inner"):
        out.append(out[-1].inner)
    return out


def test_every_layer_of_the_flown_stack_keeps_the_contract(flown_stack):
    stack, injected, _ = flown_stack
    layers = _layers(stack)
    assert [type(s) for s in layers] == [RaisingStack, BiasCorrectedStack, GuardedStack, ControlStack]
    for layer in layers:
        _assert_keeps(layer, ControlStackLike)
    for cls in (RaisingStack, BiasCorrectedStack, GuardedStack):
        assert not any("__getattr__" in vars(base) for base in cls.__mro__ if base is not object), cls
    core = layers[-1]
    assert stack.kind is core.kind and stack.reference is core.reference
    assert stack.observer is core.observer and core.observer is not None


def test_the_flown_stack_steps_through_every_layer(flown_stack):
    stack, injected, scenario = flown_stack
    guarded = _layers(stack)[2]
    eta, nu = np.asarray(scenario.eta0, float), np.zeros(4)
    stack.reset()
    outs = [stack.step(k / 30, eta, nu) for k in range(3)]
    assert all(isinstance(out, ControlStep) for out in outs)
    assert [out.ok for out in outs] == [True, True, False]  # solver call 2 fails (injected)
    stack.notify_sent(np.zeros(4))
    with pytest.raises(InjectedFault):
        stack.step(3 / 30, eta, nu)
    assert stack.report()["level"] == "normal"  # the guard's report, through the outer layers
    guarded.drop_estimates()
    assert stack.observer is None  # the forwarding is live, not a copy taken at construction


def test_the_failing_solver_keeps_the_solver_contract(flown_stack):
    _, injected, _ = flown_stack
    core = _layers(flown_stack[0])[-1]
    assert isinstance(injected, FailingSolver) and core.nmpc.solver is injected
    _assert_keeps(injected.inner, OcpSolver)
    _assert_keeps(injected, OcpSolver)
    assert not any("__getattr__" in vars(base) for base in FailingSolver.__mro__ if base is not object)
    # the optional members are forwarded where the inner solver has them, and absent where it has not
    assert injected.build_info is injected.inner.build_info and injected.qp_stats is injected.inner.qp_stats

    class Bare:
        name = "bare"

        def solve(self, params, guess_x, guess_mu): ...

    bare = FailingSolver(Bare(), 0, 1)
    _assert_keeps(bare, OcpSolver)
    assert getattr(bare, "parts_ms", {}) == {} and getattr(bare, "build_info", None) is None
