"""Reference trajectories eta_d(t) = [x, y, z, psi] (inertial frame, z up, psi CCW from x)
with their first and second time derivatives, evaluated analytically."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

_MIN_SPEED_M_S = 1e-3  # below this the path tangent is undefined; yaw rate is taken as zero


class AxisSignal(Protocol):
    def derivative(self, t, order: int = 0): ...


def _derivatives(signal, t, count: int) -> list:
    if hasattr(signal, "derivatives"):
        return signal.derivatives(t, count)
    return [signal.derivative(t, k) for k in range(count)]


@dataclass(frozen=True)
class TangentYaw:
    """psi_d = atan2(y_d', x_d'), as the paper's Table 2; `offset_rad` turns the nose."""

    offset_rad: float = 0.0


@dataclass(frozen=True)
class RefSample:
    """eta_d and its derivatives; each array has shape (n, 4) (or (4,) for a scalar t)."""

    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


@dataclass(frozen=True)
class Reference:
    x: AxisSignal
    y: AxisSignal
    z: AxisSignal
    yaw: AxisSignal | TangentYaw

    def sample(self, t) -> RefSample:
        t_arr = np.atleast_1d(np.asarray(t, float))
        tangent = isinstance(self.yaw, TangentYaw)
        pos = [_derivatives(axis, t_arr, 4 if tangent and i < 2 else 3)
               for i, axis in enumerate((self.x, self.y, self.z))]
        yaw = self._tangent_yaw(pos[0], pos[1]) if tangent else _derivatives(self.yaw, t_arr, 3)
        eta, eta_dot, eta_ddot = (np.stack([pos[0][k], pos[1][k], pos[2][k], yaw[k]], axis=-1)
                                  for k in range(3))
        eta[:, 3] = np.arctan2(np.sin(eta[:, 3]), np.cos(eta[:, 3]))
        if np.ndim(t) == 0:
            return RefSample(eta[0], eta_dot[0], eta_ddot[0])
        return RefSample(eta, eta_dot, eta_ddot)

    def _tangent_yaw(self, x_derivs, y_derivs):
        _, dx, ddx, dddx = x_derivs
        _, dy, ddy, dddy = y_derivs
        speed2 = dx * dx + dy * dy
        moving = speed2 > _MIN_SPEED_M_S**2
        safe2 = np.where(moving, speed2, 1.0)
        psi = np.arctan2(dy, dx) + self.yaw.offset_rad
        cross = dx * ddy - dy * ddx                       # psi' = cross / |v|^2
        psi_dot = np.where(moving, cross / safe2, 0.0)
        cross_dot = dx * dddy - dy * dddx
        speed2_dot = 2.0 * (dx * ddx + dy * ddy)
        psi_ddot = np.where(moving, (cross_dot * safe2 - cross * speed2_dot) / safe2**2, 0.0)
        return psi, psi_dot, psi_ddot
