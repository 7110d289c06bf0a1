"""The control stack's bridge to its compiled period (controllers/step_function.py).

`CompiledPeriod.prepare` does what the numpy branch of `ControlStack.step` does before the
solve, by one StepFunction call: the estimators' state goes in from their objects (through
their public accessors) and comes back into them, so either branch can run any period."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from flightspec.reference import Reference
from offboard.controllers.delay import DelayCompensator
from offboard.controllers.ocp import NX, OcpParams
from offboard.controllers.step_function import StepFunction
from offboard.estimators import AdaptiveLaw, MomentumObserver


class Prepared(NamedTuple):
    """What a period hands the NMPC, and the estimators' outputs (model frames)."""

    params: OcpParams
    d_obs: np.ndarray
    mu_adapt: np.ndarray
    d_adapt: np.ndarray
    xi_hat: np.ndarray
    eta_now: np.ndarray  # the reference at the measurement's time
    at_limit: bool | None  # the adaptive estimate at a projection bound; None without a law


class CompiledPeriod:
    """A StepFunction with the stack's fixed parts: the reference, the dead-time predictor."""

    def __init__(self, fn: StepFunction, reference: Reference, delay: DelayCompensator):
        self.fn = fn
        self._reference = reference
        self._delay = delay
        self._N = fn.shape.N
        self._offsets = np.arange(self._N + 1) * fn.shape.dt

    def prepare(
        self,
        t0: float,
        t_now: float,
        eta: np.ndarray,
        nu: np.ndarray,
        mu_acted: np.ndarray,
        mu_last: np.ndarray,
        observer: MomentumObserver | None,
        law: AdaptiveLaw | None,
        planned_commands: Callable[[], np.ndarray | None],
        unapplied: np.ndarray,
        saturated: np.ndarray,
    ) -> Prepared:
        """t0: where the prediction starts; t_now: the measurement's time. observer, law: the
        stack's estimators now (None once dropped); their state is updated in place."""
        fn = self.fn
        q, r = fn.views_in, fn.views_out
        q["t0"][0], q["t_now"][0] = t0, t_now
        q["x_meas"][:4], q["x_meas"][4:] = eta, nu
        q["mu_acted"][:] = mu_acted
        q["mu_last"][:] = mu_last
        if observer is not None:
            sample = observer.last_sample
            has_prev = sample is not None and bool(np.isfinite(sample[0]).all())
            if has_prev:
                q["obs_p_prev"][:], q["obs_cnu_prev"][:] = sample
            q["obs_has_prev"][0], q["obs_d_hat"][:], q["obs_on"][0] = has_prev, observer.d_hat, 1.0
        else:
            q["obs_on"][0] = 0.0
        if fn.shape.delay_steps:
            planned = planned_commands()
            acting = q["acting"].reshape(fn.shape.delay_steps, 4)
            for j in range(fn.shape.delay_steps):
                acting[j] = self._delay.acting_input(j, planned)
        if law is not None:
            q["xi_hat"][:], q["weight"][:] = law.xi_hat, law.feedback_weight
            q["unapplied"][:], q["saturated"][:] = unapplied, saturated
        q["ad_on"][0] = law is not None
        if not fn.shape.symbolic_ref:
            ref = self._reference.sample(np.concatenate([[t_now], t0 + self._offsets]))
            q["ref"].reshape(self._N + 2, 12)[:] = np.hstack([ref.eta, ref.eta_dot, ref.eta_ddot])
        fn.evaluate()
        if observer is not None:
            observer.load_state(r["d_obs"].copy(), r["obs_p"].copy(), r["obs_cnu"].copy())
        if law is not None:
            law.load_state(r["xi_hat"].copy(), r["weight"].copy())
            at_limit = bool(r["at_limit"][0])
            xi_hat = law.xi_hat.copy()
        else:
            at_limit, xi_hat = None, np.zeros(0)
        p, N = r["p"], self._N
        o = NX + 4 * (N + 1)
        params = OcpParams(
            p[:NX].copy(),
            p[NX:o].reshape(N + 1, 4).copy(),
            p[o : o + 4 * N].reshape(N, 4).copy(),
            p[o + 4 * N : o + 8 * N].reshape(N, 4).copy(),
            mu_last,
        )
        return Prepared(
            params,
            r["d_obs"].copy(),
            r["mu_adapt"].copy(),
            r["d_adapt"].copy(),
            xi_hat,
            r["eta_ref_now"].copy(),
            at_limit,
        )
