"""The paper's model, eqs. (2)-(6), written once for numpy values and CasADi symbols.

Each function builds its matrix from rows of scalar expressions; `_ops(...)` picks
numpy or CasADi from the argument types, so both forms come from the same lines.

eta = [x, y, z, psi] inertial (z up); nu = [u_l fwd, u_m left, u_n up, omega yaw rate].
xi is indexed from 0 here: xi[0] is the paper's xi1.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


class _NumpyOps:
    sin, cos = staticmethod(np.sin), staticmethod(np.cos)

    @staticmethod
    def matrix(rows):
        return np.array(rows, dtype=float)


class _CasadiOps:
    sin, cos = staticmethod(ca.sin), staticmethod(ca.cos)

    @staticmethod
    def matrix(rows):
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def _ops(*args):
    """numpy unless an argument is (or holds) a CasADi symbol; the numeric case is checked first,
    as it is the one on the control loop's hot path."""
    for value in args:
        if isinstance(value, _CASADI_TYPES):
            return _CasadiOps
        if isinstance(value, (list, tuple)) and any(isinstance(v, _CASADI_TYPES) for v in value):
            return _CasadiOps
    return _NumpyOps


def kinematics_J(psi, offset_ab=(0.0, 0.0)):
    """J(psi) of eq. (2): eta_dot = J nu, for the point of interest at offset (a, b)."""
    ops = _ops(psi)
    a, b = offset_ab
    c, s = ops.cos(psi), ops.sin(psi)
    rho1 = a * s + b * c
    rho2 = a * c - b * s
    return ops.matrix([[c, -s, 0, -rho1], [s, c, 0, rho2], [0, 0, 1, 0], [0, 0, 0, 1]])


def kinematics_J_dpsi(psi, offset_ab=(0.0, 0.0)):
    """dJ/dpsi, used for the time derivative of the adaptive law's reference velocity."""
    ops = _ops(psi)
    a, b = offset_ab
    c, s = ops.cos(psi), ops.sin(psi)
    rho1 = a * s + b * c
    rho2 = a * c - b * s
    return ops.matrix([[-s, -c, 0, -rho2], [c, -s, 0, -rho1], [0, 0, 0, 0], [0, 0, 0, 0]])


def inertia_M(xi, offset_ab=(0.0, 0.0)):
    """M(xi, a, b) of eq. (4), with its yaw column bound to the offset as its yaw row is.

    Printed, (4) has xi2 and xi4 alone in the yaw column: a yaw acceleration would then push a
    vehicle whose point of interest is its centre (a = b = 0) forward and sideways. Table 1 gives
    xi2 = xi4 = 1.0000, exactly the value of the seven parameters (4) does multiply by a or b and
    that a = b = 0 leaves out of the fit: so xi2, xi4 were not identified either, and belong to the
    offset too. Here M_14 = b xi2 and M_24 = a xi4, mirroring M_41 = b xi6 and M_42 = a xi7
    (docs/derivation.md section 1 has the derivation and what the printed form did in flight)."""
    ops = _ops(xi)
    a, b = offset_ab
    return ops.matrix(
        [
            [xi[0], 0, 0, b * xi[1]],
            [0, xi[2], 0, a * xi[3]],
            [0, 0, xi[4], 0],
            [b * xi[5], a * xi[6], 0, xi[7] * (a * a + b * b) + xi[8]],
        ]
    )


def coriolis_C(xi, nu, offset_ab=(0.0, 0.0)):
    """C(xi, nu, a, b) of eq. (4); omega = nu[3] couples the axes."""
    ops = _ops(xi, nu)
    a, b = offset_ab
    w = nu[3]
    return ops.matrix(
        [
            [xi[9], w * xi[10], 0, a * w * xi[11]],
            [w * xi[12], xi[13], 0, b * w * xi[14]],
            [0, 0, xi[15], 0],
            [a * w * xi[16], b * w * xi[17], 0, xi[18]],
        ]
    )


def regressor_Y(nu_dot, nu, offset_ab=(0.0, 0.0)):
    """Y(nu_dot, nu), 4 x 19, with Y xi = M nu_dot + C nu (eq. 6)."""
    ops = _ops(nu_dot, nu)
    a, b = offset_ab
    d1, d2, d3, d4 = (nu_dot[i] for i in range(4))
    v1, v2, v3, w = (nu[i] for i in range(4))
    z = 0
    return ops.matrix(
        [
            # xi1 xi2 xi3 xi4 xi5 xi6 xi7 xi8 xi9 | xi10 xi11 xi12 xi13 xi14 xi15 xi16 xi17 xi18 xi19
            [d1, b * d4, z, z, z, z, z, z, z, v1, w * v2, a * w * w, z, z, z, z, z, z, z],
            [z, z, d2, a * d4, z, z, z, z, z, z, z, z, w * v1, v2, b * w * w, z, z, z, z],
            [z, z, z, z, d3, z, z, z, z, z, z, z, z, z, z, v3, z, z, z],
            [z, z, z, z, z, b * d1, a * d2, (a * a + b * b) * d4, d4, z, z, z, z, z, z, z, a * w * v1, b * w * v2, w],
        ]
    )
