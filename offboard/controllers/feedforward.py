"""The model's inverse dynamics along a reference: the command that makes the NMPC's model
follow eta_d, mu_ff = M nu_d_dot + C(nu_d) nu_d (eq. 4 with nu_d = J(psi_d)^-1 eta_d_dot)."""

from __future__ import annotations

import numpy as np

from offboard.model.forms import coriolis_C, inertia_M, kinematics_J, kinematics_J_dpsi


class Feedforward:
    """`__call__` vectorised over the horizon's nodes; `per_node` the independent check."""

    def __init__(self, xi, offset_ab):
        self._xi = np.asarray(xi, float)
        self._offset_ab = offset_ab
        self._M = inertia_M(self._xi, offset_ab)
        # C(nu) = C0 + omega C1 (eq. 4 is affine in omega): lets __call__ run vectorised
        self._C0 = coriolis_C(self._xi, np.zeros(4), offset_ab)
        self._C1 = coriolis_C(self._xi, np.array([0.0, 0.0, 0.0, 1.0]), offset_ab) - self._C0

    def __call__(self, psi_d: np.ndarray, eta_d_dot: np.ndarray, eta_d_ddot: np.ndarray) -> np.ndarray:
        """mu_ff per node (n, 4) from psi_d (n,), eta_d_dot and eta_d_ddot (n, 4).

        J(psi)^-1 in closed form (rotation block transposed, offset column moved across),
        exact for any offset (a, b); C is affine in omega.
        """
        psi_d = np.asarray(psi_d, float)
        v = np.asarray(eta_d_dot, float)
        acc = np.asarray(eta_d_ddot, float)
        a, b = self._offset_ab
        c, s = np.cos(psi_d), np.sin(psi_d)
        rho1, rho2 = a * s + b * c, a * c - b * s  # eq. (3)
        w, w_dot = v[:, 3], acc[:, 3]  # J's last row: omega = psi_dot
        # J = [[R(psi), o], [0, I]], o = [-rho1, rho2, 0]: nu_xy = R' (eta_dot_xy - o_xy omega)
        nu = np.empty_like(v)
        px, py = v[:, 0] + rho1 * w, v[:, 1] - rho2 * w
        nu[:, 0], nu[:, 1], nu[:, 2], nu[:, 3] = c * px + s * py, c * py - s * px, v[:, 2], w
        # nu_dot = J^-1 (eta_ddot - dJ/dpsi nu psi_dot)
        qx = acc[:, 0] + (s * nu[:, 0] + c * nu[:, 1] + rho2 * w) * w
        qy = acc[:, 1] - (c * nu[:, 0] - s * nu[:, 1] - rho1 * w) * w
        nu_dot = np.empty_like(v)
        px, py = qx + rho1 * w_dot, qy - rho2 * w_dot
        nu_dot[:, 0], nu_dot[:, 1], nu_dot[:, 2], nu_dot[:, 3] = c * px + s * py, c * py - s * px, acc[:, 2], w_dot
        return nu_dot @ self._M.T + nu @ self._C0.T + w[:, None] * (nu @ self._C1.T)

    def per_node(self, psi_d, eta_d_dot, eta_d_ddot) -> np.ndarray:
        """The same, one node at a time with numpy solves: the independent check for tests."""
        out = np.empty((len(psi_d), 4))
        for k, psi in enumerate(psi_d):
            J = kinematics_J(psi, self._offset_ab)
            nu_d = np.linalg.solve(J, eta_d_dot[k])
            nu_d_dot = np.linalg.solve(
                J, eta_d_ddot[k] - kinematics_J_dpsi(psi, self._offset_ab) @ nu_d * eta_d_dot[k, 3]
            )
            out[k] = self._M @ nu_d_dot + coriolis_C(self._xi, nu_d, self._offset_ab) @ nu_d
        return out
