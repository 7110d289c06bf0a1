"""A PX4-like multicopter cascade for the 6-DoF plant: velocity -> acceleration -> attitude -> rates.

Pure numpy, no I/O. Frames: world ENU (z up), body FLU (z along the thrust), the same as the
rigid-body simulator's. One `step` per physics step turns the commanded velocity (the
paper's mu: body-heading FLU velocity + yaw rate) into a collective thrust (N) and body
rates (rad/s), the "thrust + body rates" input of the simulated airframe.

    mu (heading-frame velocity, yaw rate)
      -> world velocity setpoint, clamped to the vertical/horizontal speed limits
      -> setpoint shaper: acceleration and jerk limited (no overshoot of the setpoint)
      -> velocity PI (+ shaped acceleration as feed-forward) -> acceleration command
      -> thrust vector m (a + g e_z), vertical first, tilt limited, thrust limited
      -> attitude setpoint (thrust direction + yaw setpoint integrated from the yaw rate)
      -> rate setpoint = P on the attitude error + yaw-rate feed-forward, rate limited

Limits and gains default to PX4 1.14's multicopter defaults (parameter names in comments).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_M_S2 = 9.81
E_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Limits:
    """The autopilot's limits (PX4 parameter in each comment)."""

    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    acc_hor_max_m_s2: float = 5.0  # MPC_ACC_HOR_MAX
    acc_up_max_m_s2: float = 4.0  # MPC_ACC_UP_MAX
    acc_down_max_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk_max_m_s3: float = 8.0  # MPC_JERK_MAX
    vel_hor_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    vel_up_max_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    vel_down_max_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    rate_rp_max_rad_s: float = math.radians(220.0)  # MC_ROLLRATE_MAX / MC_PITCHRATE_MAX
    rate_yaw_max_rad_s: float = math.radians(200.0)  # MC_YAWRATE_MAX
    thrust_min_frac: float = 0.12  # MPC_THR_MIN (of the maximum thrust)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"cascade limit {name} must be a positive number, got {value}")
        if not self.tilt_max_rad < math.pi / 2:
            raise ValueError(f"tilt_max_rad must be below pi/2, got {self.tilt_max_rad}")
        if not self.thrust_min_frac < 1:
            raise ValueError(f"thrust_min_frac must be below 1, got {self.thrust_min_frac}")


@dataclass(frozen=True)
class Gains:
    """Loop gains (PX4 parameter in each comment)."""

    vel_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC, (m/s^2)/(m/s)
    vel_i_xy: float = 0.4  # MPC_XY_VEL_I_ACC
    vel_p_z: float = 4.0  # MPC_Z_VEL_P_ACC
    vel_i_z: float = 2.0  # MPC_Z_VEL_I_ACC
    att_p_rp: float = 6.5  # MC_ROLL_P / MC_PITCH_P, (rad/s)/rad
    att_p_yaw: float = 2.8  # MC_YAW_P
    integ_max_m_s2: float = 3.0  # anti-windup bound of the velocity integrator


@dataclass(frozen=True)
class Command:
    """What the cascade hands the airframe, and the setpoints it used (for logs and tests)."""

    thrust_n: float
    rates_flu_rad_s: np.ndarray  # body rates setpoint
    vel_sp_enu_m_s: np.ndarray  # shaped velocity setpoint
    acc_sp_enu_m_s2: np.ndarray  # acceleration command (after the tilt/thrust limits)
    yaw_sp_enu_rad: float


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def yaw_of(rot: np.ndarray) -> float:
    """ZYX yaw of a body-to-world rotation (rad, ENU: 0 = east, counter-clockwise)."""
    return math.atan2(rot[1, 0], rot[0, 0])


def euler_zyx(rot: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a body-to-world rotation, ZYX convention."""
    pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    return math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0])


def yaw_rate_of(rot: np.ndarray, rates_body: np.ndarray) -> float:
    """d(yaw)/dt (ZYX) from the body rates: (q sin(roll) + r cos(roll)) / cos(pitch)."""
    roll, pitch, _ = euler_zyx(rot)
    c = math.cos(pitch)
    if abs(c) < 1e-6:
        c = math.copysign(1e-6, c)
    return (rates_body[1] * math.sin(roll) + rates_body[2] * math.cos(roll)) / c


def attitude_from_thrust_yaw(thrust_dir: np.ndarray, yaw_rad: float) -> np.ndarray:
    """The rotation whose body z is `thrust_dir` and whose heading is `yaw_rad` (ENU)."""
    x, y, z = thrust_dir / math.sqrt(thrust_dir[0] ** 2 + thrust_dir[1] ** 2 + thrust_dir[2] ** 2)
    hx, hy = math.cos(yaw_rad), math.sin(yaw_rad)
    # b2 = b3 x heading, normalised (b3 within 90 deg of e_z by the tilt limit: never parallel)
    b2x, b2y, b2z = -z * hy, z * hx, x * hy - y * hx
    n = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x, b2y, b2z = b2x / n, b2y / n, b2z / n
    # b1 = b2 x b3
    b1x, b1y, b1z = b2y * z - b2z * y, b2z * x - b2x * z, b2x * y - b2y * x
    return np.array([[b1x, b2x, x], [b1y, b2y, y], [b1z, b2z, z]])


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _limit_norm(v: np.ndarray, n_max: float) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v * (n_max / n) if n > n_max else v


class Cascade:
    """The PX4-like controller above the airframe; state: shaped setpoint, integrator, yaw setpoint."""

    def __init__(self, mass_kg: float, thrust_max_n: float, limits: Limits = Limits(), gains: Gains = Gains()):
        if not (mass_kg > 0 and thrust_max_n > mass_kg * GRAVITY_M_S2):
            raise ValueError(f"thrust_max_n {thrust_max_n} must exceed the weight of {mass_kg} kg")
        self.mass_kg = mass_kg
        self.thrust_max_n = thrust_max_n
        self.lim = limits
        self.gains = gains
        self.vel_ref = np.zeros(3)  # shaped velocity setpoint (ENU)
        self.acc_ref = np.zeros(3)  # its acceleration (feed-forward)
        self.integ = np.zeros(3)  # velocity-loop integrator (m/s^2)
        self.yaw_sp = 0.0

    def reset(self, vel_enu_m_s: np.ndarray, yaw_rad: float) -> None:
        """Start from the current motion (e.g. on the ground, or when a mode takes over)."""
        self.vel_ref = np.array(vel_enu_m_s, float)
        self.acc_ref = np.zeros(3)
        self.integ = np.zeros(3)
        self.yaw_sp = yaw_rad

    def velocity_setpoint(self, mu: tuple[float, float, float, float], yaw_rad: float) -> np.ndarray:
        """mu's heading-frame velocity in the world, clamped to the speed limits."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        v = np.array(
            [
                c * mu[0] - s * mu[1],
                s * mu[0] + c * mu[1],
                _clamp(mu[2], -self.lim.vel_down_max_m_s, self.lim.vel_up_max_m_s),
            ]
        )
        return _limit_norm(v, self.lim.vel_hor_max_m_s)

    def _shape(self, vel_sp: np.ndarray, dt: float) -> None:
        """Move the reference toward the setpoint with bounded acceleration and jerk.

        Horizontal (as a vector, so the path stays straight) and vertical apart: the wanted
        acceleration points at the setpoint with the largest size from which a jerk-limited stop
        still ends there (|a| <= sqrt(2 J |e|)); the reference never steps past the setpoint."""
        lim = self.lim
        jerk = lim.jerk_max_m_s3
        step = jerk * dt
        a_max = ((lim.acc_hor_max_m_s2, lim.acc_hor_max_m_s2), (lim.acc_up_max_m_s2, lim.acc_down_max_m_s2))
        for part, (up, down) in zip((slice(0, 2), slice(2, 3)), a_max):
            err = vel_sp[part] - self.vel_ref[part]
            size = float(np.sqrt(np.sum(err**2)))
            if size < 1e-12:  # on the setpoint: the feed-forward fades at the jerk limit
                self.acc_ref[part] -= np.clip(self.acc_ref[part], -step, step)
                continue
            direction = err / size
            limit = up if (part.start == 0 or direction[0] > 0) else down
            a_des = direction * min(limit, math.sqrt(2.0 * jerk * size))
            change = a_des - self.acc_ref[part]
            n = float(np.sqrt(np.sum(change**2)))
            self.acc_ref[part] += change * (min(1.0, step / n) if n > 0 else 0.0)
            new = self.vel_ref[part] + self.acc_ref[part] * dt
            if float(np.dot(vel_sp[part] - new, err)) <= 0.0:  # reached or passed: land on it
                new = vel_sp[part].copy()
            self.vel_ref[part] = new

    def step(
        self, mu: tuple[float, float, float, float], rot: np.ndarray, vel_enu_m_s: np.ndarray, dt: float
    ) -> Command:
        """One control step from the attitude `rot` (body FLU -> world ENU) and the world velocity."""
        lim, k = self.lim, self.gains
        yaw = yaw_of(rot)
        self._shape(self.velocity_setpoint(mu, yaw), dt)
        err = self.vel_ref - vel_enu_m_s
        kp = np.array([k.vel_p_xy, k.vel_p_xy, k.vel_p_z])
        ki = np.array([k.vel_i_xy, k.vel_i_xy, k.vel_i_z])
        acc = self.acc_ref + kp * err + self.integ
        # vertical first: its acceleration limits, then the tilt and thrust limits on the horizontal
        acc[2] = _clamp(acc[2], -lim.acc_down_max_m_s2, lim.acc_up_max_m_s2)
        acc[:2] = _limit_norm(acc[:2], lim.acc_hor_max_m_s2)
        thrust = self.mass_kg * (acc + GRAVITY_M_S2 * E_Z)
        t_min = lim.thrust_min_frac * self.thrust_max_n
        thrust[2] = _clamp(thrust[2], t_min, self.thrust_max_n)
        hor_max = min(
            thrust[2] * math.tan(lim.tilt_max_rad), math.sqrt(max(0.0, self.thrust_max_n**2 - thrust[2] ** 2))
        )
        saturated = bool(
            thrust[2] != self.mass_kg * (acc[2] + GRAVITY_M_S2) or math.hypot(thrust[0], thrust[1]) > hor_max
        )
        thrust = _limit_norm(thrust, hor_max)
        acc_out = thrust / self.mass_kg - GRAVITY_M_S2 * E_Z
        if not saturated:  # anti-windup: integrate only while the command is not limited
            self.integ = np.clip(self.integ + ki * err * dt, -k.integ_max_m_s2, k.integ_max_m_s2)
        # attitude: thrust direction + the yaw one step ahead at the commanded rate (PX4 with a yaw-rate
        # setpoint and no yaw: the heading is not held, the rate is fed forward, nothing winds up)
        yaw_rate_sp = _clamp(mu[3], -lim.rate_yaw_max_rad_s, lim.rate_yaw_max_rad_s)
        self.yaw_sp = wrap_pi(yaw + yaw_rate_sp * dt)
        rot_sp = attitude_from_thrust_yaw(thrust, self.yaw_sp)
        e = 0.5 * (rot_sp.T @ rot - rot.T @ rot_sp)
        att_err = np.array([e[2, 1], e[0, 2], e[1, 0]])  # vee map of the skew part
        kp_att = np.array([k.att_p_rp, k.att_p_rp, k.att_p_yaw])
        rates = -kp_att * att_err + yaw_rate_sp * (rot.T @ E_Z)
        rates[:2] = np.clip(rates[:2], -lim.rate_rp_max_rad_s, lim.rate_rp_max_rad_s)
        rates[2] = _clamp(rates[2], -lim.rate_yaw_max_rad_s, lim.rate_yaw_max_rad_s)
        collective = float(thrust @ rot[:, 2])  # the part of the thrust vector the body can give now
        collective = _clamp(collective, t_min, self.thrust_max_n)
        return Command(collective, rates, self.vel_ref.copy(), acc_out, self.yaw_sp)


class RateLoop:
    """Body rates -> moments (N m): J (k e + k_i integral(e)) + omega x J omega, e = omega_sp - omega.

    The integral (PX4's MC_*RATE_I) removes the steady error a constant moment leaves, e.g. the
    rotor-drag damping of a sustained yaw rate; it is bounded against wind-up."""

    def __init__(self, inertia: np.ndarray, gain_1_s: float, integral_1_s2: float, integ_max_rad_s: float = 1.0):
        self.inertia = np.asarray(inertia, float)
        self.k = gain_1_s
        self.ki = integral_1_s2
        self.integ_max = integ_max_rad_s
        self.integ = np.zeros(3)

    def reset(self) -> None:
        self.integ = np.zeros(3)

    def moments(self, rates_sp: np.ndarray, rates: np.ndarray, dt: float) -> np.ndarray:
        err = rates_sp - rates
        self.integ = np.clip(self.integ + err * dt, -self.integ_max, self.integ_max)
        jx, jy, jz = self.inertia @ rates
        wx, wy, wz = rates
        gyro = np.array([wy * jz - wz * jy, wz * jx - wx * jz, wx * jy - wy * jx])  # omega x J omega
        return self.inertia @ (self.k * err + self.ki * self.integ) + gyro


def _largest_fraction(base: np.ndarray, delta: np.ndarray, lo: float, hi: float) -> float:
    """The largest s in [0, 1] with lo <= base + s delta <= hi on every rotor (0 if base is outside)."""
    s = 1.0
    for a, b in zip(base, delta):
        if b > 1e-12:
            s = min(s, (hi - a) / b)
        elif b < -1e-12:
            s = min(s, (lo - a) / b)
    return max(0.0, s)


class Mixer:
    """Thrust + moments -> rotor thrusts, giving up yaw first, then roll/pitch, as PX4's mixer does.

    `allocation` maps rotor thrusts to [T, Mx, My, Mz]; its inverse is applied in three parts
    (collective, roll/pitch, yaw), each scaled down only as far as the rotor limits force."""

    def __init__(self, allocation: np.ndarray, rotor_thrust_max_n: float):
        self.inverse = np.linalg.inv(allocation)
        self.f_max = rotor_thrust_max_n

    def rotor_thrusts(self, thrust_n: float, moments: np.ndarray) -> np.ndarray:
        inv = self.inverse
        f_t = inv[:, 0] * thrust_n
        f_rp = inv[:, 1] * moments[0] + inv[:, 2] * moments[1]
        f_y = inv[:, 3] * moments[2]
        f_t = np.clip(f_t, 0.0, self.f_max)
        base = f_t + _largest_fraction(f_t, f_rp, 0.0, self.f_max) * f_rp
        out = base + _largest_fraction(base, f_y, 0.0, self.f_max) * f_y
        return np.clip(out, 0.0, self.f_max)
