"""The ground truth as CSV (--truth-log): time, disturbance time, state, command, disturbance, mode.

One row per call of `write`, flushed at once so a tool can follow the file while the plant runs.
Columns: TRUTH_COLUMNS (the plant's state is ENU pose and FLU body velocities; t_dist_s is empty
while the disturbance does not act).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence

TRUTH_COLUMNS = (
    "t_s",
    "t_dist_s",
    "x_m",
    "y_m",
    "z_m",
    "psi_rad",
    "u_l_m_s",
    "u_m_m_s",
    "u_n_m_s",
    "omega_rad_s",
    "mu_x",
    "mu_y",
    "mu_z",
    "mu_yaw",
    "d_x",
    "d_y",
    "d_z",
    "d_yaw",
    "armed",
    "mode",
)


class TruthLog:
    def __init__(self, file):
        self.file = file
        self._writer = csv.writer(file)

    def header(self) -> None:
        self._writer.writerow(list(TRUTH_COLUMNS))

    def write(
        self,
        t_s: float,
        t_dist_s: float | None,
        state: Sequence[float],
        mu: Sequence[float],
        d: Sequence[float],
        armed: bool,
        mode: str,
    ) -> None:
        self._writer.writerow(
            [
                f"{t_s:.4f}",
                "" if t_dist_s is None else f"{t_dist_s:.4f}",
                *(f"{v:.6f}" for v in state),
                *(f"{v:.6f}" for v in mu),
                *(f"{v:.6f}" for v in d),
                int(armed),
                mode,
            ]
        )
        self.file.flush()
