"""The five controllers as one composition: NMPC + (optional) observer + (optional)
adaptive law. They differ only in the disturbance the prediction holds and whether
the adaptive correction is added:

    nominal       d = 0 in the prediction,            mu = mu_c
    adaptive      d = 0,                              mu = mu_c + mu_hat_u      (eq. 14-15)
    mod           d = d_hat (held over the horizon),  mu = mu_c                 (eq. 36)
    adaptive_mod  d = d_hat,                          mu = mu_c + mu_hat_u      (eq. 38)
    oracle        d = d_true(t) over the horizon,     mu = mu_c                 (yardstick)

In eq. (38) the observer's estimate is subtracted explicitly; here it enters the
prediction (as in MOD-NMPC), so the NMPC subtracts it while respecting the bounds.

Parts: the estimators (offboard/estimators), the dead-time predictor (delay.py), the
feed-forward (feedforward.py), the NMPC over its solver (nmpc.py) and, with a compiled solver,
the period before the solve as one CasADi call (compiled_period.py, step_function.py). What the
flight loop relies on of a stack is `ControlStackLike` (contract.py).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightspec import VehicleSpec
from flightspec.reference import Reference, RefSample
from offboard.controllers.compiled_period import CompiledPeriod, Prepared
from offboard.controllers.delay import DelayCompensator, belief_of, command_rate_limit, observer_gain
from offboard.controllers.feedforward import Feedforward
from offboard.controllers.nmpc import Fallback, Nmpc
from offboard.controllers.ocp import OcpParams, OcpSpec
from offboard.controllers.settings import ControllerConfig
from offboard.controllers.solvers import make_solver
from offboard.controllers.step_function import StepFunction
from offboard.estimators import AdaptiveLaw, MomentumObserver
from offboard.frames import wrap_pi


class ControllerKind(enum.Enum):
    NOMINAL = "nominal"
    ADAPTIVE = "adaptive"
    MOD = "mod"
    ADAPTIVE_MOD = "adaptive_mod"
    ORACLE = "oracle"

    @property
    def uses_observer(self) -> bool:
        return self in (ControllerKind.MOD, ControllerKind.ADAPTIVE_MOD)

    @property
    def uses_adaptive(self) -> bool:
        return self in (ControllerKind.ADAPTIVE, ControllerKind.ADAPTIVE_MOD)


FLIGHT_CONTROLLERS = ("nominal", "adaptive", "mod", "adaptive_mod")
ALL_CONTROLLERS = FLIGHT_CONTROLLERS + ("oracle",)


@dataclass(frozen=True)
class ControlStep:
    """What one control period decided and why (all model frames)."""

    mu: np.ndarray  # command to send (clamped, finite)
    mu_nmpc: np.ndarray  # NMPC part mu_c
    mu_adaptive: np.ndarray  # adaptive part mu_hat_u (zeros if unused)
    d_hat_observer: np.ndarray
    d_hat_adaptive: np.ndarray
    xi_hat: np.ndarray
    eta_ref: np.ndarray  # eta_d at the measurement's time (t - state age): what the state is judged by
    ok: bool
    fallback: Fallback
    status: str
    iterations: int
    solve_ms: float  # solver only
    compute_ms: float  # estimators + feed-forward + solve


class ControlStack:
    """One controller of the five; the flight loop's side of it is `ControlStackLike`
    (controllers/contract.py)."""

    def __init__(
        self,
        kind: ControllerKind,
        vehicle: VehicleSpec,
        config: ControllerConfig,
        reference: Reference,
        oracle_disturbance: Callable | None = None,
        solver=None,
        compiled_step: bool | None = None,
    ):
        """compiled_step: the period's arithmetic around the solve as one CasADi Function
        (controllers/step_function.py); default: with a compiled solver (rti-jit), so the
        other backends keep the numpy path, the reference it is tested against."""
        self.kind = kind
        self.config = config
        self.reference = reference
        self.dt = config.dt
        self.N = config.horizon_steps
        offset_ab = vehicle.offset_m[:2]
        xi = np.asarray(vehicle.xi, float)
        self.feedforward_model = Feedforward(xi, offset_ab)
        spec = OcpSpec(
            xi=vehicle.xi,
            offset_ab=offset_ab,
            horizon_steps=self.N,
            dt=self.dt,
            Q=config.Q,
            R=config.R,
            R_rate=config.R_rate,
            mu_max=config.mu_max,
            nu_max=config.nu_max,
        )
        self.nmpc = Nmpc(spec, solver if solver is not None else make_solver(config.solver, spec))
        belief = belief_of(vehicle, config)
        self.delay = DelayCompensator(vehicle.xi, offset_ab, belief, self.dt, config.link_round_trip_s)
        K_o = observer_gain(config.K_o, belief, config.observer_delay_margin)
        self.observer = MomentumObserver(vehicle.xi, offset_ab, K_o, self.dt) if kind.uses_observer else None
        self.adaptive = AdaptiveLaw(vehicle.xi, offset_ab, config.adaptive, self.dt) if kind.uses_adaptive else None
        if kind is ControllerKind.ORACLE and oracle_disturbance is None:
            raise ValueError("the oracle controller needs the true disturbance")
        self._oracle = oracle_disturbance
        self._mu_max = np.asarray(config.mu_max, float)
        mu_rate = command_rate_limit(vehicle.xi, vehicle.response, config.mu_rate_max)
        self._mu_step_max = mu_rate * self.dt  # what the autopilot can follow per period
        self._offsets = np.arange(self.N + 1) * self.dt
        if compiled_step is None:
            compiled_step = bool(getattr(self.nmpc.solver, "build_info", {}).get("jit"))
        self.step_function = None  # the compiled period's Function, if the stack runs one
        self._compiled = None
        if compiled_step and kind is not ControllerKind.ORACLE:
            self.step_function = StepFunction(
                spec,
                xi,
                offset_ab,
                self.observer.alpha if self.observer else np.zeros(4),
                self.adaptive,
                reference,
                self.delay.max_steps if self.delay.active else 0,
                config.cost == "feedforward",
            )
            self._compiled = CompiledPeriod(self.step_function, reference, self.delay)
        self.reset()

    def reset(self) -> None:
        self.nmpc.reset()
        if self.observer:
            self.observer.reset()
        if self.adaptive:
            self.adaptive.reset()
        self.delay.reset()
        self._mu_last = np.zeros(4)
        self._pending: tuple[float, np.ndarray] | None = None  # last sent, not yet in the delay history
        self._unapplied = np.zeros(4)  # the adaptive correction's part the limits took away
        self._added = np.zeros(4)  # the adaptive correction added to last period's command
        self.reference_ff = np.zeros(4)  # the last step's feed-forward for the reference alone (guard.py)
        self._nmpc_saturated = np.zeros(4, bool)  # the NMPC's command at its bound, per axis
        self.at_limit = False  # the adaptive estimate at a projection bound (last step)
        self.parts_ms: dict[str, float] = {}  # last step's time per part (offboard bench)

    def notify_sent(self, mu: np.ndarray, t: float | None = None) -> None:
        """Tell the stack what was actually sent: without t, instead of the command of the
        last step; with t, a command sent at t without a step (e.g. zero while telemetry
        was stale), which the dead-time predictor then counts as one of its period's."""
        self._mu_last = np.asarray(mu, float).copy()
        if t is None:
            if self._pending is not None:
                self._pending = (self._pending[0], self._mu_last)
            return
        self._flush_sent()
        self._pending = (float(t), self._mu_last)

    def report(self) -> dict:
        """What the stack has to say after a flight: nothing of its own (a wrapper adds its part)."""
        return {}

    def _flush_sent(self) -> None:
        if self._pending is not None:
            self.delay.record_sent(*self._pending)
            self._pending = None

    def step(self, t: float, eta: np.ndarray, nu: np.ndarray, state_age_s: float = 0.0) -> ControlStep:
        """One period at scenario time t on a state measured state_age_s before t.

        The prediction rolls that state over the dead time (which holds the link's round trip),
        so it ends when the command sent now starts to act: t - state_age_s + horizon_shift_s.
        The reference is sampled there; eta_ref in the result is the reference at the state's
        own time, so eta_ref - eta is the tracking error (not a look-ahead)."""
        start = time.perf_counter()
        eta = np.asarray(eta, float)
        nu = np.asarray(nu, float)
        self._flush_sent()
        clock = time.perf_counter
        mu_acted = self.delay.applied(t) if self.delay.active else self._mu_last
        # plan from where the vehicle will be when this command starts to act
        t_meas = t - state_age_s
        t0 = t_meas + self.delay.horizon_shift_s
        if self._compiled is not None and np.isfinite(eta).all() and np.isfinite(nu).all():
            pre = self._compiled.prepare(
                t0,
                t_meas,
                eta,
                nu,
                mu_acted,
                self._mu_last,
                self.observer,
                self.adaptive,
                self._planned_commands,
                self._unapplied,
                self._nmpc_saturated,
            )
            if pre.at_limit is not None:
                self.at_limit = pre.at_limit
            if self.config.cost == "feedforward":  # mu_ff = ff - d_pred: the reference's part back out
                self.reference_ff = pre.params.mu_ff[0] + pre.params.d[0]
            else:
                r0 = self.reference.sample(np.array([t0]))
                self.reference_ff = self.feedforward(r0.eta[:, 3], r0.eta_dot, r0.eta_ddot)[0]
            t_ff = clock()
            parts = {"prepare": (t_ff - start) * 1e3}
        else:
            pre, parts = self._prepare_numpy(t0, t_meas, eta, nu, mu_acted, start)
            t_ff = clock()
        out = self.nmpc.step(pre.params)
        t_nmpc = clock()
        mu_adapt = pre.mu_adapt
        added = mu_adapt if out.fallback is Fallback.NONE else np.zeros(4)
        mu = self._limit(out.mu, added)
        self._pending = (float(t), self._mu_last)
        end = clock()
        self.parts_ms = {
            **parts,
            "nmpc": (t_nmpc - t_ff) * 1e3,
            "limits": (end - t_nmpc) * 1e3,
            **getattr(self.nmpc.solver, "parts_ms", {}),
        }
        return ControlStep(
            mu,
            out.mu,
            mu_adapt,
            pre.d_obs,
            pre.d_adapt,
            pre.xi_hat,
            pre.eta_now,
            out.ok,
            out.fallback,
            out.status,
            out.iterations,
            out.solve_ms,
            (end - start) * 1e3,
        )

    def _prepare_numpy(self, t0: float, t_meas: float, eta, nu, mu_acted, start: float):
        """The period before the solve in numpy (the reference the compiled period is held to)."""
        clock = time.perf_counter
        d_obs = self.observer.step(nu, mu_acted) if self.observer else np.zeros(4)
        x0 = np.concatenate([eta, nu])
        if self.delay.active:
            oracle = self._oracle if self.kind is ControllerKind.ORACLE else None
            x0 = self.delay.predict(x0, t_meas, oracle or d_obs, self._planned_commands())
        t_est = clock()
        both = self.reference.sample(np.concatenate(([t_meas], t0 + self._offsets)))
        eta_now = both.eta[0]
        ref = RefSample(both.eta[1:], both.eta_dot[1:], both.eta_ddot[1:])
        t_ref = clock()
        if self.adaptive:
            # on the predicted state: its sigma feedback then acts when it is due, not tau late
            ad = self.adaptive.step(
                x0[:4],
                x0[4:],
                ref.eta[0],
                ref.eta_dot[0],
                ref.eta_ddot[0],
                unapplied=self._unapplied,
                saturated=self._nmpc_saturated,
            )
            mu_adapt, d_adapt, xi_hat = ad.mu_hat_u, ad.d_hat, ad.xi_hat
            self.at_limit = ad.at_limit
        else:
            mu_adapt, d_adapt, xi_hat = np.zeros(4), np.zeros(4), np.zeros(0)
        t_adapt = clock()
        if self._oracle is not None and self.kind is ControllerKind.ORACLE:
            d_pred = np.atleast_2d(self._oracle(t0 + self._offsets[:-1]))
        else:
            d_pred = np.tile(d_obs, (self.N, 1))
        eta_ref = ref.eta.copy()
        eta_ref[:, 3] = x0[3] + np.unwrap(wrap_pi(ref.eta[:, 3] - x0[3]))
        ff = self.feedforward(ref.eta[:-1, 3], ref.eta_dot[:-1], ref.eta_ddot[:-1])
        self.reference_ff = ff[0]  # what the reference alone asks of this command (guard.py judges the rest)
        mu_ff = ff - d_pred if self.config.cost == "feedforward" else np.zeros((self.N, 4))
        params = OcpParams(x0, eta_ref, mu_ff, d_pred, self._mu_last)
        t_ff = clock()
        parts = {
            "estimators": (t_est - start + t_adapt - t_ref) * 1e3,
            "reference": (t_ref - t_est + t_ff - t_adapt) * 1e3,
        }
        return Prepared(params, d_obs, mu_adapt, d_adapt, xi_hat, eta_now, None), parts

    def _limit(self, mu_nmpc: np.ndarray, added: np.ndarray) -> np.ndarray:
        """The command sent: the NMPC's plus the adaptive correction, inside the rate limit (what the
        autopilot can follow) and the bounds; keeps what the law's anti-windup needs of it."""
        wanted = mu_nmpc + added
        if not np.isfinite(wanted).all():
            wanted = np.nan_to_num(wanted, nan=0.0, posinf=0.0, neginf=0.0)
        mu = np.clip(wanted, self._mu_last - self._mu_step_max, self._mu_last + self._mu_step_max)
        mu = np.clip(mu, -self._mu_max, self._mu_max)
        # what of the adaptive correction the limits took away (for the law's anti-windup)
        self._unapplied = np.clip(wanted - mu, np.minimum(added, 0.0), np.maximum(added, 0.0))
        self._nmpc_saturated = np.abs(mu_nmpc) >= self._mu_max * (1 - 1e-6)
        self._added = added
        self._mu_last = mu.copy()
        return mu

    def _planned_commands(self) -> np.ndarray | None:
        """What will be sent over the prediction's roll: the last plan plus the adaptive correction
        (held). Without the correction an axis whose dead time is shorter than the roll is predicted
        off by it, which the law then sees as error and integrates against itself."""
        planned = self.nmpc.planned_inputs()
        return None if planned is None else planned + self._added

    def feedforward(self, psi_d: np.ndarray, eta_d_dot: np.ndarray, eta_d_ddot: np.ndarray) -> np.ndarray:
        """mu_ff = M nu_d_dot + C(nu_d) nu_d along the reference, per node (controllers/feedforward.py)."""
        return self.feedforward_model(psi_d, eta_d_dot, eta_d_ddot)
