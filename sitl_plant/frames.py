"""Frames and angles of the plant: the only place in sitl_plant where frames change.

Model frames (the paper's, shared with offboard by convention, duplicated on purpose):
inertial ENU (x east, y north, z up, psi CCW from east), body FLU (forward, left, up),
nu = [u_l, u_m, u_n, omega]. MAVLink is NED / FRD:
north = y_enu, east = x_enu, down = -z_enu; psi_ned = pi/2 - psi_enu;
FRD vx = u_l, vy = -u_m, vz = -u_n, yaw_rate_ned = -omega.
Pure functions on floats (the plant runs them hundreds of times a second).
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi
EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius; flat-earth offsets from home


def wrap_pi(angle: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]."""
    wrapped = math.fmod(angle + math.pi, TWO_PI)
    if wrapped < 0.0:
        wrapped += TWO_PI
    wrapped -= math.pi
    return math.pi if wrapped == -math.pi else wrapped


def yaw_enu_to_ned(psi_enu: float) -> float:
    return wrap_pi(math.pi / 2 - psi_enu)


def yaw_ned_to_enu(psi_ned: float) -> float:
    return wrap_pi(math.pi / 2 - psi_ned)


def enu_to_ned(x_e: float, y_n: float, z_u: float) -> tuple[float, float, float]:
    """Position or velocity ENU -> NED."""
    return y_n, x_e, -z_u


def ned_to_enu(n: float, e: float, d: float) -> tuple[float, float, float]:
    return e, n, -d


def flu_to_frd(u_l: float, u_m: float, u_n: float, omega: float) -> tuple[float, float, float, float]:
    """Body velocity + yaw rate FLU (model nu) -> FRD (vx, vy, vz, yaw_rate_ned)."""
    return u_l, -u_m, -u_n, -omega


def frd_to_flu(vx: float, vy: float, vz: float, yaw_rate_ned: float) -> tuple[float, float, float, float]:
    return vx, -vy, -vz, -yaw_rate_ned


def body_flu_to_enu(u_l: float, u_m: float, psi_enu: float) -> tuple[float, float]:
    """Rotate a horizontal body FLU vector into ENU by yaw only."""
    c, s = math.cos(psi_enu), math.sin(psi_enu)
    return c * u_l - s * u_m, s * u_l + c * u_m


def enu_to_body_flu(v_e: float, v_n: float, psi_enu: float) -> tuple[float, float]:
    """Rotate a horizontal ENU vector into body FLU by yaw only (inverse of body_flu_to_enu)."""
    c, s = math.cos(psi_enu), math.sin(psi_enu)
    return c * v_e + s * v_n, -s * v_e + c * v_n


def body_ned_to_local_ned(vx: float, vy: float, psi_ned: float) -> tuple[float, float]:
    """MAV_FRAME_BODY_NED x/y -> local north/east: rotated by yaw only (PX4 semantics)."""
    c, s = math.cos(psi_ned), math.sin(psi_ned)
    return c * vx - s * vy, s * vx + c * vy


def quaternion_ned_from_yaw(psi_ned: float) -> tuple[float, float, float, float]:
    """[w, x, y, z] rotating FRD into NED for a level vehicle with heading psi_ned."""
    return math.cos(psi_ned / 2), 0.0, 0.0, math.sin(psi_ned / 2)


def local_to_global(north_m: float, east_m: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """Flat-earth offset from home -> (lat_deg, lon_deg); fine over a few km."""
    lat = lat0_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon


def quaternion_ned_from_euler(roll: float, pitch: float, psi_ned: float) -> tuple[float, float, float, float]:
    """[w, x, y, z] rotating FRD into NED for ZYX Euler angles (roll, pitch, yaw), rad."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(psi_ned / 2), math.sin(psi_ned / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
