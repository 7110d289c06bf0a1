"""Angles and frames: the only place where frames change.

Model frames (the paper's, docs/paper.md): inertial ENU (x east, y north, z up, psi CCW
from east); body FLU (forward, left, up), nu = [u_l, u_m, u_n, omega] with omega the yaw
rate CCW positive. MAVLink is NED (north, east, down, yaw clockwise from north) and body
FRD (forward, right, down). Relations used throughout:

    north = y_enu, east = x_enu, down = -z_enu,      psi_ned = pi/2 - psi_enu (wrapped)
    vx_frd = u_l, vy_frd = -u_m, vz_frd = -u_n,      yaw_rate_ned = -omega

The model neglects roll and pitch, so "body" velocities are yaw-rotated world
velocities (MAVLink's BODY_NED frame), not attitude-rotated ones.

Every function is pure (numpy in, numpy/float out) and has its inverse here; the tests
round-trip them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_pi(angle):
    """Wrap an angle (rad) to (-pi, pi]; works on scalars and arrays.

    A Python or numpy float takes a path without arrays (it runs several times per control
    period, and a 0-d array costs far more than the arithmetic): Python's float % is numpy's mod
    (fmod, then the divisor's sign), so both paths give the same bits."""
    if isinstance(angle, float):
        w = (angle + math.pi) % (2 * math.pi) - math.pi
        return math.pi if w == -math.pi else float(w)
    wrapped = np.mod(np.asarray(angle, float) + np.pi, 2 * np.pi) - np.pi
    out = np.where(wrapped == -np.pi, np.pi, wrapped)
    return float(out) if np.ndim(out) == 0 else out


# --- inertial frame: ENU <-> NED -----------------------------------------------------------


def vec_enu_to_ned(vec_enu) -> np.ndarray:
    """Position or velocity [east, north, up] -> [north, east, down] (same units)."""
    v = np.asarray(vec_enu, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def vec_ned_to_enu(vec_ned) -> np.ndarray:
    """Position or velocity [north, east, down] -> [east, north, up] (same units)."""
    v = np.asarray(vec_ned, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


position_enu_to_ned_m = velocity_enu_to_ned_m_s = vec_enu_to_ned
position_ned_to_enu_m = velocity_ned_to_enu_m_s = vec_ned_to_enu


def yaw_enu_to_ned_rad(psi_enu_rad):
    """Heading CCW from east -> heading CW from north, wrapped to (-pi, pi]."""
    if isinstance(psi_enu_rad, float):
        return wrap_pi(math.pi / 2 - psi_enu_rad)
    return wrap_pi(np.pi / 2 - np.asarray(psi_enu_rad, float))


def yaw_ned_to_enu_rad(psi_ned_rad):
    """Heading CW from north -> heading CCW from east, wrapped to (-pi, pi]."""
    if isinstance(psi_ned_rad, float):
        return wrap_pi(math.pi / 2 - psi_ned_rad)
    return wrap_pi(np.pi / 2 - np.asarray(psi_ned_rad, float))


def yaw_rate_flu_to_frd_rad_s(omega_flu_rad_s):
    """Yaw rate CCW positive (about up) -> CW positive (about down)."""
    out = -np.asarray(omega_flu_rad_s, float)
    return float(out) if np.ndim(out) == 0 else out


yaw_rate_frd_to_flu_rad_s = yaw_rate_flu_to_frd_rad_s


# --- body frame: FLU <-> FRD ---------------------------------------------------------------


def vel_body_flu_to_frd_m_s(vel_flu) -> np.ndarray:
    """[forward, left, up] -> [forward, right, down]."""
    v = np.asarray(vel_flu, float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


vel_body_frd_to_flu_m_s = vel_body_flu_to_frd_m_s


# --- world <-> yaw-rotated body ------------------------------------------------------------


def vel_world_ned_to_body_frd_m_s(vel_ned, psi_ned_rad) -> np.ndarray:
    """World NED velocity -> BODY_NED (yaw-rotated) FRD velocity; vz stays world-down."""
    v = np.asarray(vel_ned, float)
    c, s = np.cos(psi_ned_rad), np.sin(psi_ned_rad)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def vel_body_frd_to_world_ned_m_s(vel_frd, psi_ned_rad) -> np.ndarray:
    """BODY_NED FRD velocity -> world NED: vN = c vx - s vy, vE = s vx + c vy (PX4's BODY_NED)."""
    v = np.asarray(vel_frd, float)
    c, s = np.cos(psi_ned_rad), np.sin(psi_ned_rad)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def vel_world_enu_to_body_flu_m_s(vel_enu, psi_enu_rad) -> np.ndarray:
    """World ENU velocity -> yaw-rotated body FLU velocity (the model's u_l, u_m, u_n)."""
    v = np.asarray(vel_enu, float)
    c, s = np.cos(psi_enu_rad), np.sin(psi_enu_rad)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def vel_body_flu_to_world_enu_m_s(vel_flu, psi_enu_rad) -> np.ndarray:
    v = np.asarray(vel_flu, float)
    c, s = np.cos(psi_enu_rad), np.sin(psi_enu_rad)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


# --- whole model state <-> MAVLink telemetry --------------------------------------------------


def model_state_from_ned(pos_ned_m, vel_ned_m_s, yaw_ned_rad: float, yaw_rate_ned_rad_s: float):
    """LOCAL_POSITION_NED + ATTITUDE -> (eta, nu) in model frames.

    eta = [x_east_m, y_north_m, z_up_m, psi_enu_rad] (eq. 1), nu = [u_l, u_m, u_n, omega] (eq. 2);
    nu's linear part is the world velocity rotated by yaw into FLU. Written on scalars (it runs
    every control period; an array per component costs more than the arithmetic), with the same
    float operations as vec_ned_to_enu and vel_world_enu_to_body_flu_m_s, so the same bits."""
    north, east, down = (float(v) for v in pos_ned_m)
    v_north, v_east, v_down = (float(v) for v in vel_ned_m_s)
    psi_enu = yaw_ned_to_enu_rad(float(yaw_ned_rad))
    c, s = math.cos(psi_enu), math.sin(psi_enu)
    eta = np.array([east, north, -down, psi_enu])
    nu = np.array([c * v_east + s * v_north, -s * v_east + c * v_north, -v_down, -float(yaw_rate_ned_rad_s)])
    return eta, nu


def model_state_to_ned(eta, nu):
    """Inverse of model_state_from_ned: -> (pos_ned_m, vel_ned_m_s, yaw_ned_rad, yaw_rate_ned_rad_s)."""
    eta = np.asarray(eta, float)
    nu = np.asarray(nu, float)
    pos_ned = vec_enu_to_ned(eta[:3])
    vel_ned = vec_enu_to_ned(vel_body_flu_to_world_enu_m_s(nu[:3], eta[3]))
    return pos_ned, vel_ned, yaw_enu_to_ned_rad(eta[3]), yaw_rate_flu_to_frd_rad_s(nu[3])


# --- velocity setpoints -------------------------------------------------------------------

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8
# SET_POSITION_TARGET_LOCAL_NED type_mask: ignore position (1|2|4), acceleration (64|128|256),
# force (512) and yaw (1024); use velocity and yaw rate. MAVSDK's set_velocity_body sends it.
TYPE_MASK_VELOCITY_YAW_RATE = 1479


@dataclass(frozen=True)
class VelocitySetpoint:
    """The numbers of one SET_POSITION_TARGET_LOCAL_NED velocity + yaw-rate setpoint."""

    coordinate_frame: int
    type_mask: int
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    yaw_rate_rad_s: float

    @property
    def values(self) -> tuple[float, float, float, float]:
        return (self.vx_m_s, self.vy_m_s, self.vz_m_s, self.yaw_rate_rad_s)


def setpoint_body_ned_from_mu(mu_flu) -> VelocitySetpoint:
    """Model command mu = [u_l, u_m, u_n, omega] (FLU) -> BODY_NED velocity + yaw rate (PX4).

    PX4 rotates BODY_NED x/y by yaw only, which is exactly the model's body frame."""
    mu = np.asarray(mu_flu, float)
    v = vel_body_flu_to_frd_m_s(mu[:3])
    return VelocitySetpoint(
        MAV_FRAME_BODY_NED,
        TYPE_MASK_VELOCITY_YAW_RATE,
        float(v[0]),
        float(v[1]),
        float(v[2]),
        float(yaw_rate_flu_to_frd_rad_s(mu[3])),
    )


def setpoint_local_ned_from_mu(mu_flu, psi_enu_rad: float) -> VelocitySetpoint:
    """Model command -> LOCAL_NED velocity + yaw rate, rotated with the measured heading.

    Used for ArduPilot: every Copter version reads LOCAL_NED velocity the same way, whereas
    the meaning of BODY_NED changed between releases (3.x treated it as LOCAL_NED)."""
    mu = np.asarray(mu_flu, float)
    v = vec_enu_to_ned(vel_body_flu_to_world_enu_m_s(mu[:3], psi_enu_rad))
    return VelocitySetpoint(
        MAV_FRAME_LOCAL_NED,
        TYPE_MASK_VELOCITY_YAW_RATE,
        float(v[0]),
        float(v[1]),
        float(v[2]),
        float(yaw_rate_flu_to_frd_rad_s(mu[3])),
    )


def mu_from_setpoint(sp: VelocitySetpoint, psi_enu_rad: float = 0.0) -> np.ndarray:
    """Inverse of the two builders above (psi only matters for LOCAL_NED)."""
    if sp.coordinate_frame == MAV_FRAME_BODY_NED:
        v_flu = vel_body_frd_to_flu_m_s([sp.vx_m_s, sp.vy_m_s, sp.vz_m_s])
    elif sp.coordinate_frame == MAV_FRAME_LOCAL_NED:
        v_flu = vel_world_enu_to_body_flu_m_s(vec_ned_to_enu([sp.vx_m_s, sp.vy_m_s, sp.vz_m_s]), psi_enu_rad)
    else:
        raise ValueError(f"unsupported frame {sp.coordinate_frame}")
    return np.array([v_flu[0], v_flu[1], v_flu[2], yaw_rate_frd_to_flu_rad_s(sp.yaw_rate_rad_s)])
