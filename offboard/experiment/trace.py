"""A time series of one flight: what was measured, referenced, commanded and estimated.

One format for `offboard experiment` (in-process) and `offboard run` (over MAVLink),
so metrics, CSV and figures are computed by the same code."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

AXES = ("x", "y", "z", "psi")
VEL = ("ul", "um", "un", "w")
MU = ("mu_x", "mu_y", "mu_z", "mu_yaw")

# column name -> width; the CSV has one column per component, e.g. eta_x, eta_ref_psi
COLUMNS = {
    "eta": AXES, "nu": VEL, "eta_ref": AXES, "mu": MU, "mu_nmpc": MU, "mu_adaptive": MU,
    "d_true": MU, "d_hat_observer": MU, "d_hat_adaptive": MU,
    # adaptive parameters [inertia x y z yaw, damping x y z yaw, bias x y z yaw]; NaN when unused
    "xi_hat": tuple(f"{g}_{a}" for g in ("inertia", "damping", "bias") for a in ("x", "y", "z", "yaw")),
}
SCALARS = ("t", "solve_ms", "step_ms", "iterations", "ok", "fallback")


@dataclass
class Trace:
    controller: str
    dt: float
    rows: dict[str, list] = field(default_factory=lambda: {k: [] for k in (*SCALARS, *COLUMNS)})

    def append(self, t, eta, nu, step, d_true, step_ms) -> None:
        """Append one control period; `step` is a ControlStep (or anything with its fields)."""
        r = self.rows
        r["t"].append(float(t))
        r["eta"].append(np.asarray(eta, float).copy())
        r["nu"].append(np.asarray(nu, float).copy())
        r["eta_ref"].append(np.asarray(step.eta_ref, float).copy())
        for key in ("mu", "mu_nmpc", "mu_adaptive", "d_hat_observer", "d_hat_adaptive"):
            r[key].append(np.asarray(getattr(step, key), float).copy())
        xi_hat = np.asarray(getattr(step, "xi_hat", ()), float)
        r["xi_hat"].append(xi_hat.copy() if xi_hat.size == 12 else np.full(12, np.nan))
        r["d_true"].append(np.full(4, np.nan) if d_true is None else np.asarray(d_true, float).copy())
        r["solve_ms"].append(float(step.solve_ms))
        r["step_ms"].append(float(step_ms))
        r["iterations"].append(int(step.iterations))
        r["ok"].append(bool(step.ok))
        r["fallback"].append(step.fallback.value if hasattr(step.fallback, "value") else str(step.fallback))

    def __len__(self) -> int:
        return len(self.rows["t"])

    def array(self, key: str) -> np.ndarray:
        return np.asarray(self.rows[key], dtype=float if key != "fallback" else object)

    def write_csv(self, path: str | Path) -> None:
        path = Path(path)
        header = ["t"] + [f"{k}_{c}" for k, comps in COLUMNS.items() for c in comps] + list(SCALARS[1:])
        tmp = path.with_suffix(path.suffix + ".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for i in range(len(self)):
                row = [f"{self.rows['t'][i]:.4f}"]
                for k in COLUMNS:
                    row += [f"{v:.6g}" for v in self.rows[k][i]]
                row += [f"{self.rows['solve_ms'][i]:.4f}", f"{self.rows['step_ms'][i]:.4f}",
                        self.rows["iterations"][i], int(self.rows["ok"][i]), self.rows["fallback"][i]]
                w.writerow(row)
        tmp.replace(path)
