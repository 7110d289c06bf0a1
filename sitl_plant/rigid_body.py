"""The 6-DoF physics option (`sitl-plant --physics rigid-body`): a rigid-body quadrotor.

The airframe is RotorPy's `Multirotor` (optional extra `sixdof`: rigid body, first-order
rotor speed dynamics, parasitic and rotor drag in the air-relative velocity) with PX4 SIH's
parameter set (1 kg, 20 N maximum thrust, tau_m = 0.05 s) plus rotor drag; the wind
(sitl_plant.rigid_body_wind) is the air's velocity that drag acts on; the controller above it
is a PX4-like cascade (sitl_plant.rigid_body_cascade). RotorPy's derivative is integrated
here with a fixed-step midpoint rule at the loop's step (default 200 Hz; RotorPy's own
`step` runs an adaptive solver per call, several times slower).

Same contract as `sitl_plant.physics.Plant` (PhysicsModel): input mu = the velocity command
in the heading frame (FLU) + yaw rate, with the scenario's disturbance d added to it as eq.
(40) does; outputs eta = (x, y, z, yaw) ENU and nu = (heading-frame velocity, vertical
velocity, yaw rate). Unlike eq. (40), roll and pitch exist (`attitude_frd`), the response
to a command is the cascade's (limits included) rather than first order, and wind pushes
the vehicle through drag. Ground: z >= 0; resting on it nothing moves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl_plant.physics import ZERO4, Params, State, Vec4, no_disturbance
from sitl_plant.rigid_body_cascade import Cascade, Gains, Limits, Mixer, RateLoop, euler_zyx, yaw_rate_of
from sitl_plant.rigid_body_wind import DrydenWind, WindSpec

RATE_GAIN_1_S = 10.0  # body-rate P gain (1/s): with tau_m = 0.05 s, zeta ~0.7 at 14 rad/s
RATE_INTEGRAL_1_S2 = 5.0  # body-rate I gain: removes a steady rate error in ~2 s
ROTOR_DRAG = 1.25e-4  # k_d = k_z, N/(rad/s * m/s): about 0.35 N/(m/s) at hover (4 rotors x 700 rad/s)
GROUND_EPS_M = 1e-6
IDLE_FRACTION = 0.3  # armed on the ground: rotors at 30 % of the hover speed

# The equivalent eq. (40) form of this vehicle for the autopilot's own modes (hold, land,
# braking distance): unit steady gain, time constants of the cascade's velocity response.
EQUIVALENT_TAU_S = (0.6, 0.6, 0.3, 0.45)


class MissingExtra(RuntimeError):
    """RotorPy (the optional extra `sixdof`) is not installed."""


def _airframe_module():
    try:
        from rotorpy.vehicles import multirotor
        from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params
    except ImportError as exc:
        raise MissingExtra(
            "--physics rigid-body needs RotorPy: pip install -e '.[sixdof]' "
            f"(or pip install 'rotorpy==3.0.*'); import failed: {exc}"
        ) from None
    return multirotor, quad_params


def equivalent_params() -> Params:
    """xi of eq. (40) with M = tau, C = 1 on each axis and no coupling (see EQUIVALENT_TAU_S)."""
    xi = [0.0] * 19
    xi[0], xi[2], xi[4], xi[8] = EQUIVALENT_TAU_S
    xi[9] = xi[13] = xi[15] = xi[18] = 1.0
    return Params(tuple(xi))


@dataclass(frozen=True)
class Airframe:
    mass_kg: float
    thrust_max_n: float
    hover_rotor_rad_s: float


# state vector layout of RotorPy's Multirotor: x(3) v(3) q(4, xyzw) w(3) wind(3) rotor speeds(4)
_X, _V, _Q, _W, _WIND, _ROT = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 20)


def _rot_from_quat_xyzw(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quat_xyzw_from_yaw(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


class RigidBodyPlant:
    """A PhysicsModel: RotorPy airframe + wind + PX4-like cascade, stepped at a fixed h."""

    response = None  # the cascade is the autopilot response; no flightspec response model

    def __init__(
        self,
        eta0: Vec4 = ZERO4,
        h: float = 1.0 / 200.0,
        wind: WindSpec = WindSpec(),
        limits: Limits = Limits(),
        gains: Gains = Gains(),
    ):
        if not (0.0 < h <= 1.0 / 200.0):
            raise ValueError(f"integration step {h} s must be in (0, 1/200] s (>= 200 Hz)")
        multirotor, quad_params = _airframe_module()
        params = dict(quad_params)
        params.update(k_d=ROTOR_DRAG, k_z=ROTOR_DRAG)
        self._mr = multirotor.Multirotor(params, control_abstraction="cmd_motor_speeds", aero=True, enable_ground=False)
        n = params["num_rotors"]
        self._k_eta = params["k_eta"]
        rotor_max_n = self._k_eta * params["rotor_speed_max"] ** 2
        self.airframe = Airframe(params["mass"], n * rotor_max_n, math.sqrt(params["mass"] * 9.81 / (n * self._k_eta)))
        self.mixer = Mixer(self._mr.f_to_TM, rotor_max_n)
        self.rate_loop = RateLoop(self._mr.inertia, RATE_GAIN_1_S, RATE_INTEGRAL_1_S2)
        self.cascade = Cascade(self.airframe.mass_kg, self.airframe.thrust_max_n, limits, gains)
        self.h = h
        self.wind = DrydenWind(wind, h)
        x0, y0, z0, psi0 = eta0
        s = np.zeros(20)
        s[_X] = (x0, y0, max(0.0, z0))
        s[_Q] = _quat_xyzw_from_yaw(psi0)
        self._s = s
        self.cascade.reset(np.zeros(3), psi0)
        self.mu_effective: Vec4 = ZERO4
        self.last_d: Vec4 = ZERO4
        self.last_command = None  # the cascade's last Command (tests, logs)

    def start_hovering(self) -> None:
        """Put the vehicle in hover where it is (rotors at the hover speed), for runs that start airborne."""
        self._s[_ROT] = self.airframe.hover_rotor_rad_s
        self._s[_V] = 0.0
        self._s[_W] = 0.0
        self.cascade.reset(np.zeros(3), self.eta[3])
        self.rate_loop.reset()

    # ---------------------------------------------------------------- outputs
    @property
    def rotation(self) -> np.ndarray:
        """Body FLU -> world ENU."""
        return _rot_from_quat_xyzw(self._s[_Q])

    @property
    def eta(self) -> Vec4:
        s = self._s
        return float(s[0]), float(s[1]), float(s[2]), euler_zyx(self.rotation)[2]

    @property
    def nu(self) -> Vec4:
        s = self._s
        rot = self.rotation
        yaw = euler_zyx(rot)[2]
        c, sn = math.cos(yaw), math.sin(yaw)
        vx, vy, vz = s[_V]
        return (float(c * vx + sn * vy), float(-sn * vx + c * vy), float(vz), float(yaw_rate_of(rot, s[_W])))

    @property
    def state(self) -> State:
        return (*self.eta, *self.nu)  # type: ignore[return-value]

    @property
    def velocity_enu(self) -> np.ndarray:
        return self._s[_V].copy()

    @property
    def rotor_speeds_rad_s(self) -> np.ndarray:
        return self._s[_ROT].copy()

    @property
    def on_ground(self) -> bool:
        return self._s[2] <= GROUND_EPS_M and self._s[5] <= 0.0

    def attitude_frd(self) -> tuple[float, float, float, float, float, float]:
        """(roll, pitch, yaw, p, q, r) in MAVLink's NED/FRD convention (rad, rad/s)."""
        roll, pitch, yaw = euler_zyx(self.rotation)
        p, q, r = self._s[_W]
        # FLU -> FRD flips y and z; ENU -> NED swaps x/y and flips z: yaw_ned = pi/2 - yaw_enu
        yaw_ned = (math.pi / 2 - yaw + math.pi) % (2 * math.pi) - math.pi
        return roll, -pitch, yaw_ned, float(p), float(-q), float(-r)

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self._s)))

    # ---------------------------------------------------------------- the PhysicsModel inputs
    def command(self, t: float, mu: Vec4) -> None:
        """No response model: the cascade acts on the command at every step."""

    def reset_response(self, mu0: Vec4) -> None:
        """No response model (see `command`)."""

    def step(
        self,
        mu: Vec4,
        disturbance_t: float | None,
        disturbance: Callable[[float], Vec4] = no_disturbance,
        motors_on: bool = True,
        t: float | None = None,
    ) -> None:
        h = self.h
        s = self._s
        self.mu_effective = mu
        on_ground = self.on_ground
        if on_ground and (not motors_on or mu[2] <= 0.0):
            # resting: nothing moves, rotors at rest or idle, the cascade starts afresh
            self._rest(spin=motors_on)
            self.last_d = ZERO4
            return
        d = ZERO4 if disturbance_t is None else disturbance(disturbance_t + h / 2)
        self.last_d = d
        cmd_mu = (mu[0] + d[0], mu[1] + d[1], mu[2] + d[2], mu[3] + d[3])
        rot = self.rotation
        if motors_on:
            cmd = self.cascade.step(cmd_mu, rot, s[_V], h)
            self.last_command = cmd
            moments = self.rate_loop.moments(cmd.rates_flu_rad_s, s[_W], h)
            rotors = np.sqrt(self.mixer.rotor_thrusts(cmd.thrust_n, moments) / self._k_eta)
        else:
            rotors = np.zeros(4)
        s[_WIND] = self.wind.sample()
        self._s = self._integrate(s, rotors, h)
        if self._s[2] < 0.0:  # on or onto the ground: stop there, level, heading kept
            self._ground_contact()

    def _ground_contact(self) -> float:
        s = self._s
        yaw = euler_zyx(self.rotation)[2]
        s[2] = 0.0
        s[_V] = 0.0
        s[_W] = 0.0
        s[_Q] = _quat_xyzw_from_yaw(yaw)
        return yaw

    def _rest(self, spin: bool) -> None:
        yaw = self._ground_contact()
        self._s[_ROT] = IDLE_FRACTION * self.airframe.hover_rotor_rad_s if spin else 0.0
        self.cascade.reset(np.zeros(3), yaw)
        self.rate_loop.reset()

    def _integrate(self, s: np.ndarray, rotors: np.ndarray, h: float) -> np.ndarray:
        """One explicit midpoint (RK2) step of RotorPy's state derivative with the rotor commands held."""
        f = self._mr._s_dot_fn  # RotorPy's state derivative for fixed rotor commands
        k1 = f(0.0, s, rotors)
        k2 = f(0.0, s + h / 2 * k1, rotors)
        new = s + h * k2
        new[_Q] /= np.linalg.norm(new[_Q])
        new[_WIND] = s[_WIND]
        return new
