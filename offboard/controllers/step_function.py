"""The control period's arithmetic around the solve, as one CasADi Function.

`ControlStack.step` does, before the NMPC: the momentum observer's update, the dead-time
rollout of the measured state, the adaptive law's update, the reference over the horizon,
its yaw unwrapped near the vehicle's, and the feed-forward. In numpy that is a few hundred
calls on 4-vectors, each paying the interpreter's overhead for a few flops; here the same
equations are written in CasADi symbols and evaluated as one Function through fixed buffers.
Its output is the RTI linearisation's parameter vector itself (x0, eta_d, mu_ff, d over the
horizon, mu_prev) plus the estimators' new state.

The numpy classes stay the reference and the owner of the state: `MomentumObserver`,
`AdaptiveLaw`, `Reference.sample` and `Feedforward`. controllers/compiled_period.py reads
their state in and writes it back, so either path can run any period (the stack falls back
to numpy for a non-finite measurement, an oracle, or a reference signal with no symbolic
form here).

The symbolic forms are a second copy of each numpy one, kept equal by tests: one per
function on random inputs (tests/unit/controllers/test_step_mirrors.py), and the two paths
over whole flights (tests/unit/controllers/test_step_function.py). What mirrors what:
- `MomentumObserver.step`        -> `observer_step`
- `DelayCompensator.predict`     -> `predict` (the commands acting are inputs)
- `AdaptiveLaw.step`             -> `adaptive_step`
- `Reference.sample` (SineSum axes, tangent or SineSum yaw) -> `symbolic_reference`
- `Feedforward` and the yaw unwrap of `ControlStack.step` -> `feedforward_node`, `unwrap_near`
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from flightspec.reference import _MIN_SPEED_M_S, Reference, TangentYaw
from flightspec.signals import Sine, SineSum
from offboard.controllers.ocp import NU, NX, OcpSpec
from offboard.estimators.adaptive_law import (
    COUPLED,
    PROJECTION_BAND,
    SATURATION_FADE_S,
    SATURATION_RECOVER_S,
    AdaptiveLaw,
)
from offboard.model.forms import coriolis_C, inertia_M

TWO_PI = 2 * np.pi


# ---- scalar helpers: numpy's semantics, in SX --------------------------------------------


def _mod(x, y):
    """np.mod for floats: the remainder with the divisor's sign."""
    r = ca.fmod(x, y)
    return ca.if_else(r < 0, r + y, r)


def wrap_pi(angle):
    """offboard.frames.wrap_pi in SX: to (-pi, pi]."""
    w = _mod(angle + np.pi, TWO_PI) - np.pi
    return ca.if_else(w == -np.pi, np.pi, w)


def _clip(x, lo, hi):
    return ca.fmin(ca.fmax(x, lo), hi)


def _rotate_back(psi, offset_ab, v):
    """J(psi)^-1 v in closed form (rotation block transposed, offset column moved across)."""
    a, b = offset_ab
    c, s = ca.cos(psi), ca.sin(psi)
    rho1, rho2 = a * s + b * c, a * c - b * s  # eq. (3)
    px, py = v[0] + rho1 * v[3], v[1] - rho2 * v[3]
    return ca.vertcat(c * px + s * py, c * py - s * px, v[2], v[3])


def _J_times(psi, offset_ab, nu):
    a, b = offset_ab
    c, s = ca.cos(psi), ca.sin(psi)
    rho1, rho2 = a * s + b * c, a * c - b * s
    return ca.vertcat(c * nu[0] - s * nu[1] - rho1 * nu[3], s * nu[0] + c * nu[1] + rho2 * nu[3], nu[2], nu[3])


def _dJ_times(psi, offset_ab, nu):
    a, b = offset_ab
    c, s = ca.cos(psi), ca.sin(psi)
    rho1, rho2 = a * s + b * c, a * c - b * s
    return ca.vertcat(-s * nu[0] - c * nu[1] - rho2 * nu[3], c * nu[0] - s * nu[1] - rho1 * nu[3], 0, 0)


# ---- the reference ---------------------------------------------------------------------


def _signal_derivatives(signal, t, count: int):
    """Orders 0..count-1 of a SineSum (or Sine) at SX time t, as SineSum.derivatives; None
    for any other signal (the stack then samples the reference in numpy)."""
    if isinstance(signal, Sine):
        signal = SineSum(0.0, (signal,))
    if not isinstance(signal, SineSum):
        return None
    out = [ca.SX(signal.offset)] + [ca.SX(0.0) for _ in range(count - 1)]
    for term in signal.terms:
        w = term.freq_rad_s
        phase = w * t + term.phase_rad
        s, c = term.amplitude * ca.sin(phase), term.amplitude * ca.cos(phase)
        cycle = (s, c, -s, -c)
        for k in range(count):
            out[k] = out[k] + w**k * cycle[k % 4]
    return out


def symbolic_reference(reference: Reference, t):
    """(eta_d, eta_d_dot, eta_d_ddot) at SX time t, as Reference.sample; None if a signal has
    no symbolic form here (or the reference is not a `Reference`: then it is sampled in numpy)."""
    if not isinstance(reference, Reference):
        return None
    tangent = isinstance(reference.yaw, TangentYaw)
    pos = [
        _signal_derivatives(axis, t, 4 if tangent and i < 2 else 3)
        for i, axis in enumerate((reference.x, reference.y, reference.z))
    ]
    if any(p is None for p in pos):
        return None
    if tangent:
        _, dx, ddx, dddx = pos[0]
        _, dy, ddy, dddy = pos[1]
        speed2 = dx * dx + dy * dy
        moving = speed2 > _MIN_SPEED_M_S**2
        safe2 = ca.if_else(moving, speed2, 1.0)
        psi = ca.atan2(dy, dx) + reference.yaw.offset_rad
        cross = dx * ddy - dy * ddx
        psi_dot = ca.if_else(moving, cross / safe2, 0.0)
        cross_dot = dx * dddy - dy * dddx
        speed2_dot = 2.0 * (dx * ddx + dy * ddy)
        psi_ddot = ca.if_else(moving, (cross_dot * safe2 - cross * speed2_dot) / safe2**2, 0.0)
        yaw = (psi, psi_dot, psi_ddot)
    else:
        yaw = _signal_derivatives(reference.yaw, t, 3)
        if yaw is None:
            return None
    eta, eta_dot, eta_ddot = (ca.vertcat(pos[0][k], pos[1][k], pos[2][k], yaw[k]) for k in range(3))
    eta[3] = ca.atan2(ca.sin(eta[3]), ca.cos(eta[3]))
    return eta, eta_dot, eta_ddot


# ---- the estimators, the dead-time rollout, the feed-forward and the yaw unwrap -------


def observer_step(xi, offset_ab, alpha, dt, nu, mu_applied, p_prev, cnu_prev, has_prev, d_hat):
    """`MomentumObserver.step` in SX: has_prev 0 or 1 (a last sample to difference against).
    -> (d_hat after the step, p, C(nu) nu)."""
    M = ca.DM(inertia_M(xi, offset_ab))
    p = ca.mtimes(M, nu)
    cnu = ca.mtimes(coriolis_C(xi, nu, offset_ab), nu)
    residual = (p - p_prev) / dt - mu_applied + 0.5 * (cnu + cnu_prev)
    d_new = d_hat + has_prev * ca.DM(alpha) * (residual - d_hat)
    return d_new, p, cnu


def predict(F: ca.Function, x, acting, d, steps: int):
    """`DelayCompensator.predict` in SX: `steps` RK4 steps of the NMPC's model (F, from
    OcpSpec.discrete_dynamics) under the commands acting (NU per step, stacked), d held."""
    for j in range(steps):
        x = F(x, acting[NU * j : NU * (j + 1)], d)
    return x


def adaptive_step(law: AdaptiveLaw, eta, nu, ref0, xi_hat, weight, unapplied, saturated):
    """`AdaptiveLaw.step` in SX, on the law's gains and model, with `unapplied` and `saturated`
    given (as the stack always does) and sigma finite; the law's state (xi_hat, the feedback
    weight) is an input. -> (mu_hat_u, d_hat, xi_hat after, weight after, at_limit)."""
    g = law.gains
    eta_d, eta_d_dot, eta_d_ddot = ref0
    M, M_inv = ca.DM(law.M), ca.DM(np.linalg.inv(law.M))
    Lam = ca.DM(np.asarray(g.Lambda, float))
    # reference_velocity
    err = eta_d - eta
    err[3] = wrap_pi(err[3])
    w = eta_d_dot + Lam * err
    nu_r = _rotate_back(eta[3], law.offset_ab, w)
    w_dot = eta_d_ddot + Lam * (eta_d_dot - _J_times(eta[3], law.offset_ab, nu))
    nu_r_dot = _rotate_back(eta[3], law.offset_ab, w_dot - _dJ_times(eta[3], law.offset_ab, nu_r) * nu[3])
    sigma = nu_r - nu
    # engagement
    c, s = ca.cos(eta[3]), ca.sin(eta[3])
    body = ca.fabs(ca.vertcat(c * err[0] + s * err[1], -s * err[0] + c * err[1], err[2], err[3]))
    engage = ca.DM(np.asarray(g.engage_error, float))
    gate = _clip((engage - body) / (0.5 * engage), 0.0, 1.0)

    # regressor Y = [diag(nu_r_dot), diag(nu_r), I]: Y a = nu_r_dot*a[:4] + nu_r*a[4:8] + a[8:]
    def Y(a):
        return nu_r_dot * a[0:4] + nu_r * a[4:8] + a[8:12]

    def Yt(v):
        return ca.vertcat(nu_r_dot * v, nu_r * v, v)

    # saturation fade of the sigma feedback, per coupled group
    group_sat = ca.SX.zeros(4)
    for axes in COUPLED:
        any_sat = ca.mmax(saturated[axes.tolist()])
        for a in axes:
            group_sat[int(a)] = any_sat
    at_bound = group_sat > 0.5
    tau = ca.if_else(at_bound, SATURATION_FADE_S, SATURATION_RECOVER_S)
    target = ca.if_else(at_bound, 0.0, 1.0)
    weight = weight + (1 - ca.exp(-law.dt / tau)) * (target - weight)
    accel = Y(xi_hat) + weight * gate * ca.DM(np.asarray(g.K_sigma, float)) * sigma
    mu_hat_u = ca.mtimes(M, accel)
    d_hat = -ca.mtimes(M, Y(xi_hat))
    # the update (sigma is finite: the stack runs this path for finite measurements only)
    rates = ca.DM(g.rates)
    xi_dot = rates * Yt(gate * sigma)
    push = ca.mtimes(M, Y(xi_dot))
    frozen = (unapplied * push) > 0
    axis_of = np.tile(np.arange(4), 3)
    xi_dot = ca.vertcat(*[ca.if_else(frozen[int(a)], 0.0, xi_dot[k]) for k, a in enumerate(axis_of)])
    xi_dot[8:12] = xi_dot[8:12] - g.antiwindup_rate * ca.mtimes(M_inv, unapplied)
    grows = [(xi_dot[k] * xi_hat[k] > 0) + (xi_hat[k] == 0) > 0 for k in range(12)]
    xi_dot = ca.vertcat(
        *[ca.if_else(ca.logic_and(at_bound[int(a)], grows[k]), 0.0, xi_dot[k]) for k, a in enumerate(axis_of)]
    )
    bounds = law.bounds
    edge = ca.fabs(xi_hat) / ca.DM(np.where(bounds > 0, bounds, np.inf))
    ramp = _clip((edge - (1 - PROJECTION_BAND)) / PROJECTION_BAND, 0.0, 1.0)
    xi_dot = xi_dot - (g.leakage + g.projection_leakage * ramp) * xi_hat
    xi_new = _clip(xi_hat + law.dt * xi_dot, ca.DM(-bounds), ca.DM(bounds))
    limit = [ca.fabs(xi_new[k]) >= bounds[k] * (1 - 1e-9) for k in range(12) if bounds[k] > 0]
    at_limit = ca.mmax(ca.vertcat(*limit)) if limit else ca.SX(0)
    return mu_hat_u, d_hat, xi_new, weight, at_limit


def feedforward_node(xi, offset_ab, psi_d, v, acc):
    """`Feedforward` (controllers/feedforward.py) in SX, one node."""
    a, b = offset_ab
    c, s = ca.cos(psi_d), ca.sin(psi_d)
    rho1, rho2 = a * s + b * c, a * c - b * s
    w, w_dot = v[3], acc[3]
    px, py = v[0] + rho1 * w, v[1] - rho2 * w
    nu = ca.vertcat(c * px + s * py, c * py - s * px, v[2], w)
    qx = acc[0] + (s * nu[0] + c * nu[1] + rho2 * w) * w
    qy = acc[1] - (c * nu[0] - s * nu[1] - rho1 * w) * w
    px, py = qx + rho1 * w_dot, qy - rho2 * w_dot
    nu_dot = ca.vertcat(c * px + s * py, c * py - s * px, acc[2], w_dot)
    M = ca.DM(inertia_M(xi, offset_ab))
    return ca.mtimes(M, nu_dot) + ca.mtimes(coriolis_C(xi, nu, offset_ab), nu)


def unwrap_near(psi0, psi_d):
    """The stack's yaw unwrap in SX: x0[3] + np.unwrap(wrap_pi(psi_d - x0[3])), psi_d a list."""
    p = [wrap_pi(v - psi0) for v in psi_d]
    out, total = [psi0 + p[0]], 0
    for k in range(1, len(p)):
        d = p[k] - p[k - 1]
        dd = _mod(d + np.pi, TWO_PI) - np.pi
        dd = ca.if_else(ca.logic_and(dd == -np.pi, d > 0), np.pi, dd)
        total = total + ca.if_else(ca.fabs(d) < np.pi, 0.0, dd - d)
        out.append(psi0 + p[k] + total)
    return out


# ---- the layout of the Function's one input and one output vector ----------------------


class Layout:
    """Named consecutive slices of one flat vector."""

    def __init__(self, *fields: tuple[str, int]):
        self.slices: dict[str, slice] = {}
        o = 0
        for name, size in fields:
            self.slices[name] = slice(o, o + size)
            o += size
        self.size = o

    def split(self, vector) -> dict:
        return {name: vector[s] for name, s in self.slices.items()}

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]


@dataclass(frozen=True)
class StepShape:
    """What the Function is built for (fixed per stack)."""

    N: int
    dt: float
    delay_steps: int  # RK4 steps of the dead-time rollout (0: no rollout)
    feedforward: bool  # cost "feedforward" (else mu_ff = 0)
    symbolic_ref: bool  # the reference inside (else its samples are an input)


class StepFunction:
    """The period's arithmetic before the solve, one Function call (see the module docstring).

    Use: write the inputs into `q` (slices `inputs[name]`), `evaluate()`, read `r`
    (slices `outputs[name]`). `r[outputs["p"]]` is the RTI parameter vector."""

    def __init__(
        self,
        spec: OcpSpec,
        xi,
        offset_ab,
        observer_alpha,
        adaptive: AdaptiveLaw | None,
        reference: Reference,
        delay_steps: int,
        feedforward: bool,
    ):
        N = spec.horizon_steps
        sym_probe = symbolic_reference(reference, ca.SX.sym("t"))
        self.shape = StepShape(N, spec.dt, int(delay_steps), bool(feedforward), sym_probe is not None)
        n_ref = 0 if self.shape.symbolic_ref else 12 * (N + 2)
        self.inputs = Layout(
            ("t0", 1),
            ("t_now", 1),
            ("x_meas", NX),
            ("mu_acted", NU),
            ("obs_p_prev", 4),
            ("obs_cnu_prev", 4),
            ("obs_has_prev", 1),
            ("obs_d_hat", 4),
            ("obs_on", 1),
            ("acting", NU * self.shape.delay_steps),
            ("xi_hat", 12),
            ("weight", 4),
            ("unapplied", 4),
            ("saturated", 4),
            ("ad_on", 1),
            ("mu_last", NU),
            ("ref", n_ref),
        )
        self.outputs = Layout(
            ("p", NX + 4 * (N + 1) + 2 * NU * N + NU),
            ("x0", NX),
            ("d_obs", 4),
            ("obs_p", 4),
            ("obs_cnu", 4),
            ("mu_adapt", 4),
            ("d_adapt", 4),
            ("xi_hat", 12),
            ("weight", 4),
            ("at_limit", 1),
            ("eta_ref_now", 4),
        )
        self._xi = np.asarray(xi, float)
        self._offset = tuple(offset_ab)
        self._alpha = np.asarray(observer_alpha, float)
        self._adaptive = adaptive
        self._reference = reference
        self._spec = spec
        self.function = self._build()
        self.q = np.zeros(self.inputs.size)
        self.r = np.zeros(self.outputs.size)
        buf, self.evaluate = self.function.buffer()
        buf.set_arg(0, memoryview(self.q))
        buf.set_res(0, memoryview(self.r))
        self._buf = buf
        self.views_in = {name: self.q[sl] for name, sl in self.inputs.slices.items()}
        self.views_out = {name: self.r[sl] for name, sl in self.outputs.slices.items()}

    def _build(self) -> ca.Function:
        sh = self.shape
        N, dt = sh.N, sh.dt
        q = ca.SX.sym("q", self.inputs.size)
        i = self.inputs.split(q)
        x_meas = i["x_meas"]
        d_hat, obs_p, obs_cnu = observer_step(
            self._xi,
            self._offset,
            self._alpha,
            self._spec.dt,
            x_meas[4:],
            i["mu_acted"],
            i["obs_p_prev"],
            i["obs_cnu_prev"],
            i["obs_has_prev"],
            i["obs_d_hat"],
        )
        d_obs = i["obs_on"] * d_hat
        x0 = x_meas
        if sh.delay_steps:
            x0 = predict(self._spec.discrete_dynamics(), x0, i["acting"], d_obs, sh.delay_steps)
        times = [i["t_now"]] + [i["t0"] + k * dt for k in range(N + 1)]
        if sh.symbolic_ref:
            samples = [symbolic_reference(self._reference, t) for t in times]
        else:
            R = ca.reshape(i["ref"], 12, N + 2)
            samples = [(R[0:4, k], R[4:8, k], R[8:12, k]) for k in range(N + 2)]
        eta_now = samples[0][0]
        ref = samples[1:]
        zero = ca.SX.zeros(4)
        if self._adaptive is not None:
            mu_adapt, d_adapt, xi_new, weight, at_limit = adaptive_step(
                self._adaptive, x0[:4], x0[4:], ref[0], i["xi_hat"], i["weight"], i["unapplied"], i["saturated"]
            )
            on = i["ad_on"]
            mu_adapt, d_adapt = on * mu_adapt, on * d_adapt
        else:
            mu_adapt, d_adapt, xi_new, weight, at_limit = zero, zero, i["xi_hat"], i["weight"], ca.SX(0)
        psi = unwrap_near(x0[3], [s[0][3] for s in ref])
        eta_ref = [ca.vertcat(s[0][:3], psi[k]) for k, s in enumerate(ref)]
        if sh.feedforward:
            mu_ff = [feedforward_node(self._xi, self._offset, s[0][3], s[1], s[2]) - d_obs for s in ref[:-1]]
        else:
            mu_ff = [zero] * N
        p = ca.vertcat(x0, *eta_ref, *mu_ff, *([d_obs] * N), i["mu_last"])
        r = ca.vertcat(p, x0, d_obs, obs_p, obs_cnu, mu_adapt, d_adapt, xi_new, weight, at_limit, eta_now)
        return ca.Function("offboard_step", [q], [r], ["q"], ["r"])
