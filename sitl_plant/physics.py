"""The disturbed plant of eq. (40), written as four scalar equations (no I/O, no numpy).

    nu_dot  = M(xi)^-1 (mu + d - C(xi, nu) nu)        eq. (40), d = S tau_u
    eta_dot = J(psi) nu                                eq. (2)

eta = [x, y, z, psi] ENU, nu = [u_l, u_m, u_n, omega] body FLU, mu the velocity reference
(the autopilot command), d the disturbance added to it. xi is 0-indexed: xi[0] = xi1.
M has the structure of eq. (4), so M^-1 is solved in closed form: rows 1-3 give
nu_dot_1..3 from nu_dot_4, and row 4 after substitution gives nu_dot_4.

Ground contact (not in the paper): z >= 0. On the ground the vehicle does not slide or
yaw and the disturbance does not act; a climb command (u_n > 0) lifts it off.

Autopilot response (optional, flightspec.autopilot, the vehicle file's [autopilot_response]):
a companion's command reaches eq. (40) through per-axis dead time, lag and
acceleration/jerk limits. Then a step is semi-implicit Euler (the limits make the
right-hand side non-smooth), exactly as offboard's in-process plant does it, so both
plants fly the same vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

State = tuple[float, float, float, float, float, float, float, float]  # eta (4), nu (4)
Vec4 = tuple[float, float, float, float]
ZERO4: Vec4 = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Params:
    """xi1..xi19 (Table 1) and the point-of-interest offset (a, b) of eq. (1)."""

    xi: tuple[float, ...]
    a: float = 0.0
    b: float = 0.0

    def __post_init__(self):
        if len(self.xi) != 19:
            raise ValueError(f"xi needs 19 entries, got {len(self.xi)}")
        if self.yaw_inertia[2] == 0.0 or min(self.xi[0], self.xi[2], self.xi[4]) <= 0.0:
            raise ValueError("M(xi) is singular")

    @cached_property
    def yaw_inertia(self) -> tuple[float, float, float]:
        """(M_14, M_24, M_44 less the rows' coupling): the yaw column bound to the offset
        (offboard/model/forms.py inertia_M) and the pivot of M's elimination in `derivative`."""
        xi, a, b = self.xi, self.a, self.b
        m14, m24 = b * xi[1], a * xi[3]
        m44 = xi[7] * (a * a + b * b) + xi[8]
        return m14, m24, m44 - b * xi[5] * m14 / xi[0] - a * xi[6] * m24 / xi[2]

    @property
    def steady_gain(self) -> Vec4:
        """Diagonal of C without omega coupling: steady nu = mu / gain (1/xi10 = 1.68 forward)."""
        return self.xi[9], self.xi[13], self.xi[15], self.xi[18]


def derivative(p: Params, s: State, mu: Vec4, d: Vec4) -> State:
    """x_dot = [J(psi) nu; M^-1 (mu + d - C(nu) nu)] for x = [eta; nu]."""
    xi, a, b = p.xi, p.a, p.b
    _, _, _, psi, u_l, u_m, u_n, w = s
    # r = mu + d - C(xi, nu) nu, C of eq. (4)
    r1 = mu[0] + d[0] - (xi[9] * u_l + w * xi[10] * u_m + a * w * xi[11] * w)
    r2 = mu[1] + d[1] - (w * xi[12] * u_l + xi[13] * u_m + b * w * xi[14] * w)
    r3 = mu[2] + d[2] - xi[15] * u_n
    r4 = mu[3] + d[3] - (a * w * xi[16] * u_l + b * w * xi[17] * u_m + xi[18] * w)
    # M nu_dot = r, M = [[xi1,0,0,b xi2],[0,xi3,0,a xi4],[0,0,xi5,0],[b xi6, a xi7, 0, xi8(a^2+b^2)+xi9]]
    # (offboard/model/forms.py inertia_M: the yaw column is bound to the offset as the yaw row is)
    m14, m24, pivot = p.yaw_inertia
    w_dot = (r4 - b * xi[5] * r1 / xi[0] - a * xi[6] * r2 / xi[2]) / pivot
    ul_dot = (r1 - m14 * w_dot) / xi[0]
    um_dot = (r2 - m24 * w_dot) / xi[2]
    un_dot = r3 / xi[4]
    # J(psi) of eq. (2)
    c, sn = math.cos(psi), math.sin(psi)
    rho1 = a * sn + b * c
    rho2 = a * c - b * sn
    return (c * u_l - sn * u_m - rho1 * w, sn * u_l + c * u_m + rho2 * w, u_n, w, ul_dot, um_dot, un_dot, w_dot)


def _axpy(s: State, h: float, k: State) -> State:
    return tuple([si + h * ki for si, ki in zip(s, k)])  # type: ignore[return-value]   (a list: faster than a generator)


def rk4_step(p: Params, s: State, mu: Vec4, t: float, h: float, disturbance: Callable[[float], Vec4]) -> State:
    """One RK4 step of length h with mu held; d evaluated at t, t + h/2, t + h."""
    d0, dm, d1 = disturbance(t), disturbance(t + h / 2), disturbance(t + h)
    k1 = derivative(p, s, mu, d0)
    k2 = derivative(p, _axpy(s, h / 2, k1), mu, dm)
    k3 = derivative(p, _axpy(s, h / 2, k2), mu, dm)
    k4 = derivative(p, _axpy(s, h, k3), mu, d1)
    return tuple(
        [
            si + h / 6 * (a + 2 * b + 2 * c + e)  # type: ignore[return-value]
            for si, a, b, c, e in zip(s, k1, k2, k3, k4)
        ]
    )


def no_disturbance(_t: float) -> Vec4:
    return ZERO4


class PhysicsModel(Protocol):
    """What sitl_plant.loop needs from a physics model: the integration point of a plant.

    `Plant` below (eq. (40), the paper's model) is one; a second model (e.g. a 6-DoF rigid
    body under an autopilot cascade) plugs in by offering the same members. The input is
    always mu, the velocity reference of the autopilot command (body FLU + yaw rate, the
    paper's units), and the disturbance d(t) in the same units; the outputs are eta (ENU)
    and nu (body FLU velocity, yaw rate) as the vehicle reports them.
    """

    h: float  # fixed integration step (s)
    response: object  # flightspec.autopilot.VelocityLoop applied to companion commands, or None
    mu_effective: Vec4  # the command that drove the last step (after the response model)
    last_d: Vec4  # the disturbance applied in the last step (command units)

    @property
    def eta(self) -> Vec4: ...
    @property
    def nu(self) -> Vec4: ...
    @property
    def state(self) -> State: ...  # eta + nu (truth log)
    @property
    def on_ground(self) -> bool: ...

    def step(
        self,
        mu: Vec4,
        disturbance_t: float | None,
        disturbance: Callable[[float], Vec4] = no_disturbance,
        motors_on: bool = True,
        t: float | None = None,
    ) -> None: ...
    def command(self, t: float, mu: Vec4) -> None: ...
    def reset_response(self, mu0: Vec4) -> None: ...
    def is_finite(self) -> bool: ...


class Plant:
    """eq. (40) with ground contact, integrated at a fixed step independent of the control rate.

    `step(mu, disturbance_t, disturbance)` advances by h; `disturbance_t` is the time at
    which d(.) is evaluated (the loop's disturbance clock) or None while it must not act.
    """

    GROUND_EPS_M = 1e-6

    def __init__(self, params: Params, eta0: Vec4 = ZERO4, nu0: Vec4 = ZERO4, h: float = 1.0 / 300.0, response=None):
        if not (0.0 < h <= 1.0 / 200.0):
            raise ValueError(f"integration step {h} s must be in (0, 1/200] s (>= 200 Hz)")
        self.params = params
        self.h = h
        self.state: State = (*eta0, *nu0)  # type: ignore[assignment]
        if self.state[2] < 0.0:
            self.state = (self.state[0], self.state[1], 0.0, *self.state[3:])  # type: ignore[assignment]
        self.last_d: Vec4 = ZERO4
        self.response = response  # a flightspec.autopilot.VelocityLoop, or None
        self.mu_effective: Vec4 = ZERO4

    @property
    def eta(self) -> Vec4:
        return self.state[:4]  # type: ignore[return-value]

    @property
    def nu(self) -> Vec4:
        return self.state[4:]  # type: ignore[return-value]

    @property
    def on_ground(self) -> bool:
        return self.state[2] <= self.GROUND_EPS_M and self.state[6] <= 0.0

    def step(
        self,
        mu: Vec4,
        disturbance_t: float | None,
        disturbance: Callable[[float], Vec4] = no_disturbance,
        motors_on: bool = True,
        t: float | None = None,
    ) -> None:
        """Advance by h from simulation time t with mu held.

        With a response model, mu is the command *sent* (push it with `command(t, mu)`
        when it changes) and the effective, delayed and shaped command drives eq. (40);
        without one (or with t None) mu drives eq. (40) directly."""
        s = self.state
        shaped = self.response is not None and t is not None
        if shaped:
            mu = tuple(self.response.effective(t, self.h))  # type: ignore[assignment]
        self.mu_effective = mu
        if not motors_on and s[2] <= self.GROUND_EPS_M:
            self.state = (s[0], s[1], 0.0, s[3], 0.0, 0.0, 0.0, 0.0)
            self.last_d = ZERO4
            return
        if self.on_ground and mu[2] <= 0.0:
            # resting on the ground: a command that does not climb moves nothing
            self.state = (s[0], s[1], 0.0, s[3], 0.0, 0.0, 0.0, 0.0)
            self.last_d = ZERO4
            return
        if disturbance_t is None:
            dist, td = no_disturbance, 0.0
        else:
            dist, td = disturbance, disturbance_t
        if shaped:
            new = self._semi_implicit(s, mu, dist(td + self.h / 2))
            self.last_d = dist(td + self.h / 2)
        else:
            new = rk4_step(self.params, s, mu, td, self.h, dist)
            self.last_d = dist(td + self.h)
        if new[2] < 0.0:  # touchdown: stop at the ground
            new = (new[0], new[1], 0.0, new[3], 0.0, 0.0, 0.0, 0.0)
        self.state = new

    def command(self, t: float, mu: Vec4) -> None:
        """A new command sent at t (only meaningful with a response model)."""
        if self.response is not None:
            self.response.push(t, mu)

    def reset_response(self, mu0: Vec4) -> None:
        """Start the response model from mu0 (e.g. when a companion takes over)."""
        if self.response is not None:
            self.response.reset(mu0)

    def _semi_implicit(self, s: State, mu: Vec4, d: Vec4) -> State:
        h = self.h
        accel = derivative(self.params, s, mu, d)[4:]
        if self.response.spec.shapes_acceleration:
            accel = tuple(self.response.shape(accel, h))
        u_l, u_m, u_n, w = (s[4] + h * accel[0], s[5] + h * accel[1], s[6] + h * accel[2], s[7] + h * accel[3])
        a, b = self.params.a, self.params.b
        psi = s[3]
        c, sn = math.cos(psi), math.sin(psi)
        rho1 = a * sn + b * c
        rho2 = a * c - b * sn
        return (
            s[0] + h * (c * u_l - sn * u_m - rho1 * w),
            s[1] + h * (sn * u_l + c * u_m + rho2 * w),
            s[2] + h * u_n,
            s[3] + h * w,
            u_l,
            u_m,
            u_n,
            w,
        )

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.state)
