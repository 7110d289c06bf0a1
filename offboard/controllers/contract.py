"""The control stack's contract: what the flight loop (and `offboard run`) use of a stack.

`ControlStack` keeps it, and so does every wrapper put around it on the way to the loop
(`GuardedStack`, `BiasCorrectedStack`, `offboard.faults.RaisingStack`). A wrapper derives
from `StackWrapper`, which forwards each member of the contract to the stack inside by
name, and overrides what it changes: no attribute reaches the inner stack unlisted.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from flightspec.reference import Reference
from offboard.controllers.stack import ControllerKind, ControlStep
from offboard.estimators import MomentumObserver


@runtime_checkable
class ControlStackLike(Protocol):
    """One controller as the flight loop drives it: a step per period, told what was sent."""

    @property
    def kind(self) -> ControllerKind:
        """Which of the five controllers (its name goes into the flight's records)."""
        ...

    @property
    def reference(self) -> Reference:
        """The reference the stack tracks (the loop samples it before tracking starts)."""
        ...

    @property
    def observer(self) -> MomentumObserver | None:
        """The momentum observer, None if the controller has none (or it was dropped); the loop
        restarts it after a gap in the telemetry."""
        ...

    def reset(self) -> None:
        """Forget the flight so far (plans, estimates, commands sent)."""
        ...

    def notify_sent(self, mu: np.ndarray, t: float | None = None) -> None:
        """What was actually sent: without t, instead of the last step's command; with t, a
        command sent at t without a step."""
        ...

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, state_age_s: float = 0.0) -> ControlStep:
        """One control period at scenario time t on a state measured state_age_s before t."""
        ...

    def report(self) -> dict:
        """What the stack has to say after the flight (the guard's events; {} if nothing)."""
        ...


class StackWrapper:
    """A stack around `inner` that forwards every member of `ControlStackLike` to it."""

    def __init__(self, inner: ControlStackLike):
        self.inner = inner

    @property
    def kind(self) -> ControllerKind:
        return self.inner.kind

    @property
    def reference(self) -> Reference:
        return self.inner.reference

    @property
    def observer(self) -> MomentumObserver | None:
        return self.inner.observer

    def reset(self) -> None:
        self.inner.reset()

    def notify_sent(self, mu: np.ndarray, t: float | None = None) -> None:
        self.inner.notify_sent(mu, t)

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, state_age_s: float = 0.0) -> ControlStep:
        return self.inner.step(t, eta, nu, state_age_s)

    def report(self) -> dict:
        return self.inner.report()
