"""Angles and frames: the only place where frames change.

Model frames (the paper's): inertial ENU-like with z up, psi CCW from x; body FLU
(forward, left, up) with yaw rate CCW positive. MAVLink conversions live here too.
"""

from __future__ import annotations

import numpy as np


def wrap_pi(angle):
    """Wrap an angle (rad) to (-pi, pi]; works on scalars and arrays."""
    wrapped = np.mod(np.asarray(angle, float) + np.pi, 2 * np.pi) - np.pi
    out = np.where(wrapped == -np.pi, np.pi, wrapped)
    return float(out) if np.ndim(out) == 0 else out
