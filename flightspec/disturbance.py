"""The external/unmodeled "velocity" disturbance S tau_u of eq. (40), per body axis.

Convention used everywhere in this project: the disturbance is *added* to the command,
M nu_dot + C nu = mu + d  (eq. 40); see docs/derivation.md."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AXES = ("x", "y", "z", "yaw")


@dataclass(frozen=True)
class Disturbance:
    """d(t) = [d_x, d_y, d_z, d_yaw], each a sum of signal terms (body frame, m/s and rad/s)."""

    terms: tuple[tuple, tuple, tuple, tuple] = field(default=((), (), (), ()))

    def value(self, t) -> np.ndarray:
        t_arr = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t_arr.size, 4))
        for axis, axis_terms in enumerate(self.terms):
            for term in axis_terms:
                out[:, axis] += term.derivative(t_arr, 0)
        return out[0] if np.ndim(t) == 0 else out

    @property
    def is_zero(self) -> bool:
        return not any(self.terms)
