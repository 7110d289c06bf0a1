"""The persona's own flight control (no I/O): what a real autopilot runs in its own modes.

    position hold / land / RTL / takeoff:
        position (P) -> velocity demand (limited) -> velocity PI (integrator) -> mu
    take-off from the ground (any mode, as PX4's takeoff handling): motors spool up for
        SPOOLUP_S after arming, then the upward demand ramps from 0 to the climb speed over
        RAMP_S (PX4 MPC_SPOOLUP_TIME 1 s, MPC_TKO_RAMP_T 3 s, MPC_TKO_SPEED 1.5 m/s).

The velocity PI is what makes the persona hold against the scenario's disturbance, as a
real autopilot's velocity integrator does against wind: per body axis, with M_ii and C_ii the
diagonal of eq. (4),

    mu_i = C_ii v_i + kv_i (v_i - nu_i) + I_i,    I_i' = ki_i (v_i - nu_i)

which closes M s^2 + (C + kv) s + ki on the velocity error: kv and ki place it at
(OMEGA_RAD_S, ZETA). A constant d is rejected with I = -d, whatever the velocity limits.
While the companion flies (mu is then the companion's command) the autopilot keeps a
low-passed estimate of the disturbance it sees, d = M nu' + C nu - mu, and its own loop
starts from I = -d at a hand-back: a real autopilot's velocity integrator has been running
all along (the companion's velocity setpoints go through it), so it does not start from zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sitl_plant import frames

Vec4 = tuple[float, float, float, float]

SPOOLUP_S = 1.0  # PX4 MPC_SPOOLUP_TIME
RAMP_S = 3.0  # PX4 MPC_TKO_RAMP_T
OMEGA_RAD_S = 4.0  # velocity-loop natural frequency
ZETA = 0.8
INTEGRATOR_LIMIT = 6.0  # |I| in command units: above the paper's largest disturbance (4)
ESTIMATE_TAU_S = 0.3  # low-pass of the disturbance estimate


def diagonal_inertia(xi: tuple[float, ...] | None) -> Vec4:
    """M_11, M_22, M_33, M_44 of eq. (4) for a = b = 0 (1.0 each without xi)."""
    if xi is None:
        return 1.0, 1.0, 1.0, 1.0
    return xi[0], xi[2], xi[4], xi[8]


def stopping_point(eta: Vec4, nu: Vec4, xi: tuple[float, ...] | None) -> Vec4:
    """Where the vehicle comes to rest if its command went to zero now: p + v M_ii/C_ii per axis.

    Holding there (rather than where the mode changed) brakes without swinging back; without xi
    the vehicle holds where it is."""
    x, y, z, psi = eta
    if xi is None:
        return x, y, z, psi
    u_l, u_m, u_n, w = nu
    de, dn = frames.body_flu_to_enu(u_l * xi[0] / xi[9], u_m * xi[2] / xi[13], psi)
    return x + de, y + dn, z + u_n * xi[4] / xi[15], psi + w * xi[8] / xi[18]


@dataclass
class PositionLoop:
    """Position P -> limited velocity demand -> velocity PI -> mu (module docstring)."""

    gain: Vec4  # C_ii: mu = gain * desired steady velocity
    inertia: Vec4 = (1.0, 1.0, 1.0, 1.0)  # M_ii
    kp_xy: float = 1.0
    kp_z: float = 1.5
    kp_yaw: float = 1.5
    max_xy_m_s: float = 3.0
    max_up_m_s: float = 1.5
    max_down_m_s: float = 1.0
    max_yaw_rate: float = 1.0
    integ: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])

    def __post_init__(self):
        w, z = OMEGA_RAD_S, ZETA
        self.kv = tuple(max(0.0, 2 * z * w * m - c) for m, c in zip(self.inertia, self.gain))
        self.ki = tuple(m * w * w for m in self.inertia)

    def reset(self, d_hat: Vec4 = (0.0, 0.0, 0.0, 0.0)) -> None:
        """Start the integrators from a disturbance estimate (I = -d): bumpless hand-back."""
        lim = INTEGRATOR_LIMIT
        self.integ = [max(-lim, min(lim, -d)) for d in d_hat]

    def velocity_mu(self, v_body: Vec4, nu: Vec4, h: float, integrate: bool = True) -> Vec4:
        """The velocity PI: body FLU demand [u_l, u_m, u_n, omega] -> mu."""
        out = []
        lim = INTEGRATOR_LIMIT
        for i in range(4):
            err = v_body[i] - nu[i]
            if integrate:
                self.integ[i] = max(-lim, min(lim, self.integ[i] + self.ki[i] * err * h))
            out.append(self.gain[i] * v_body[i] + self.kv[i] * err + self.integ[i])
        return tuple(out)  # type: ignore[return-value]

    def mu(
        self,
        eta: Vec4,
        nu: Vec4,
        target: Vec4,
        h: float,
        vz_override: float | None = None,
        max_up: float | None = None,
        integrate: bool = True,
    ) -> Vec4:
        x, y, z, psi = eta
        ve = self.kp_xy * (target[0] - x)
        vn = self.kp_xy * (target[1] - y)
        speed = math.hypot(ve, vn)
        if speed > self.max_xy_m_s:
            ve, vn = ve * self.max_xy_m_s / speed, vn * self.max_xy_m_s / speed
        up = self.max_up_m_s if max_up is None else max_up
        vz = vz_override if vz_override is not None else max(-self.max_down_m_s, min(up, self.kp_z * (target[2] - z)))
        vz = min(vz, up)
        w = max(-self.max_yaw_rate, min(self.max_yaw_rate, self.kp_yaw * frames.wrap_pi(target[3] - psi)))
        u_l, u_m = frames.enu_to_body_flu(ve, vn, psi)
        return self.velocity_mu((u_l, u_m, vz, w), nu, h, integrate)


@dataclass
class DisturbanceEstimate:
    """d = M nu' + C nu - mu per body axis (diagonal of eq. (4)), low-passed over ESTIMATE_TAU_S."""

    gain: Vec4
    inertia: Vec4
    d_hat: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    _nu_prev: Vec4 | None = None

    def update(self, nu: Vec4, mu: Vec4, h: float, on_ground: bool) -> None:
        if on_ground or self._nu_prev is None:
            self._nu_prev = nu
            if on_ground:
                self.d_hat = [0.0, 0.0, 0.0, 0.0]
            return
        a = min(1.0, h / ESTIMATE_TAU_S)
        for i in range(4):
            raw = self.inertia[i] * (nu[i] - self._nu_prev[i]) / h + self.gain[i] * nu[i] - mu[i]
            self.d_hat[i] += a * (raw - self.d_hat[i])
        self._nu_prev = nu

    @property
    def value(self) -> Vec4:
        return tuple(self.d_hat)  # type: ignore[return-value]


@dataclass
class TakeoffHandling:
    """Spool-up after arming, then a ramped upward limit on leaving the ground (PX4 takeoff handling)."""

    climb_speed_m_s: float = 1.5
    armed_at: float | None = None
    ramp_t0: float | None = None
    flying: bool = False

    def arm(self, now: float) -> None:
        self.armed_at, self.ramp_t0, self.flying = now, None, False

    def landed(self) -> None:
        """Back on the ground after a flight: the next climb ramps again."""
        if self.flying:
            self.ramp_t0, self.flying = None, False

    def up_limit(self, now: float, on_ground: bool, wants_up: bool) -> float:
        """The largest upward demand allowed now (command units = m/s); inf once flying."""
        if self.flying:
            return math.inf
        if self.ramp_t0 is None and not on_ground:
            self.flying = True  # armed in the air (forced): no take-off to handle
            return math.inf
        if self.armed_at is None or now - self.armed_at < SPOOLUP_S:
            return 0.0
        if self.ramp_t0 is None:
            if not wants_up:
                return 0.0
            self.ramp_t0 = now
        frac = (now - self.ramp_t0) / RAMP_S
        if frac >= 1.0:
            self.flying = True
            return math.inf
        return self.climb_speed_m_s * frac
