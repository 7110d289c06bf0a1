"""A time series of one flight: what was measured, referenced, commanded and estimated.

One format for `offboard experiment` (in-process) and `offboard run` (over MAVLink),
so metrics, CSV and figures are computed by the same code."""

from __future__ import annotations

import csv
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


HEADER = ["t"] + [f"{k}_{c}" for k, comps in COLUMNS.items() for c in comps] + list(SCALARS[1:])


def _empty_rows() -> dict[str, list]:
    return {k: [] for k in (*SCALARS, *COLUMNS)}


class Trace:
    """Rows in memory, or, with `spool=PATH`, streamed to a CSV as they come (flushed every
    second of flight) so a long flight holds O(1) memory and a crash leaves the rows on disk;
    the rows are read back once, when a report asks for them."""

    FLUSH_EVERY = 30   # rows

    def __init__(self, controller: str, dt: float, spool: str | Path | None = None):
        self.controller = controller
        self.dt = dt
        self._rows = _empty_rows()
        self._spool = Path(spool) if spool is not None else None
        self._fh = None
        self._writer = None
        self._count = 0
        self._loaded = False
        self._pending: list[dict] = []    # rows written since the last flush (lost if the flush fails)
        self._flushed = 0
        self.spool_error: OSError | None = None   # the spool failed (full disk): rows kept in memory since

    @property
    def rows(self) -> dict[str, list]:
        if self._spool is not None and not self._loaded:
            self.close()
        if self._spool is not None and not self._loaded:
            self._rows = read_rows(self._spool) if self._spool.exists() else _empty_rows()
            self._loaded = True
        return self._rows

    def append(self, t, eta, nu, step, d_true, step_ms) -> None:
        """Append one control period; `step` is a ControlStep (or anything with its fields)."""
        xi_hat = np.asarray(getattr(step, "xi_hat", ()), float)
        row = {
            "t": float(t), "eta": np.asarray(eta, float).copy(), "nu": np.asarray(nu, float).copy(),
            "eta_ref": np.asarray(step.eta_ref, float).copy(),
            **{key: np.asarray(getattr(step, key), float).copy()
               for key in ("mu", "mu_nmpc", "mu_adaptive", "d_hat_observer", "d_hat_adaptive")},
            "xi_hat": xi_hat.copy() if xi_hat.size == 12 else np.full(12, np.nan),
            "d_true": np.full(4, np.nan) if d_true is None else np.asarray(d_true, float).copy(),
            "solve_ms": float(step.solve_ms), "step_ms": float(step_ms), "iterations": int(step.iterations),
            "ok": bool(step.ok),
            "fallback": step.fallback.value if hasattr(step.fallback, "value") else str(step.fallback),
        }
        self._count += 1
        if self._spool is None or self._loaded:
            for key, value in row.items():
                self._rows[key].append(value)
            return
        try:
            if self._fh is None:
                self._spool.parent.mkdir(parents=True, exist_ok=True)
                self._fh = self._spool.open("w", newline="")
                self._writer = csv.writer(self._fh)
                self._writer.writerow(HEADER)
            self._pending.append(row)
            self._writer.writerow(_format(row))
            if self._count % self.FLUSH_EVERY == 0:
                self._fh.flush()
                self._flushed += len(self._pending)
                self._pending = []
        except OSError as exc:
            self._spool_failed(exc)

    def _spool_failed(self, exc: OSError) -> None:
        """Keep flying on a full or vanished disk: the rows flushed to the file are read back, the
        unflushed ones (the row in hand included) come from memory, and memory holds the rest."""
        self.spool_error = exc
        try:
            if self._fh is not None:
                self._fh.close()
        except OSError:
            pass
        self._fh = self._writer = None
        try:   # a regular file only: a device (/dev/full in the tests) would read forever
            rows = read_rows(self._spool) if self._spool.is_file() else _empty_rows()
        except (OSError, ValueError, KeyError):
            rows = _empty_rows()
        self._rows = {k: v[:self._flushed] for k, v in rows.items()}
        self._loaded = True
        for row in self._pending:
            for key, value in row.items():
                self._rows[key].append(value)
        self._pending = []
        self._count = len(self._rows["t"])

    def close(self) -> None:
        """Flush and close the spool file (rows stay readable)."""
        if self._fh is not None:
            try:
                self._fh.close()
            except OSError as exc:      # the last flush met a full disk
                self._spool_failed(exc)
                return
            self._flushed += len(self._pending)
            self._pending = []
            self._fh = self._writer = None

    def __len__(self) -> int:
        return self._count if self._spool is not None and not self._loaded else len(self._rows["t"])

    def array(self, key: str) -> np.ndarray:
        return np.asarray(self.rows[key], dtype=float if key != "fallback" else object)

    def write_csv(self, path: str | Path) -> None:
        path = Path(path)
        rows = self.rows
        tmp = path.with_suffix(path.suffix + ".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(HEADER)
            for i in range(len(rows["t"])):
                w.writerow(_format({k: rows[k][i] for k in rows}))
        tmp.replace(path)
        if self._spool is not None and self._spool != path:
            self._spool.unlink(missing_ok=True)


def _format(row: dict) -> list:
    out = [f"{row['t']:.4f}"]
    for k in COLUMNS:
        out += [f"{v:.6g}" for v in row[k]]
    return out + [f"{row['solve_ms']:.4f}", f"{row['step_ms']:.4f}", row["iterations"], int(row["ok"]),
                  row["fallback"]]


def read_rows(path: str | Path) -> dict[str, list]:
    """The rows of a trace CSV (as written by write_csv or a spool)."""
    return read_rows_checked(path)[0]


def read_rows_checked(path: str | Path) -> tuple[dict[str, list], bool]:
    """(rows, cut): the complete rows of a trace CSV, and whether a last row cut short by a
    crash (no newline, missing or half-written cells) was left out. A bad row elsewhere raises."""
    rows = _empty_rows()
    with Path(path).open(newline="") as fh:
        text = fh.read()
    lines = text.splitlines(keepends=True)
    cut = bool(lines) and not lines[-1].endswith("\n")
    if cut:
        lines = lines[:-1]
    parsed = list(csv.DictReader(lines))
    for i, r in enumerate(parsed):
        try:
            if r.get("fallback") is None or None in r.values():
                raise ValueError("row has too few cells")
            values = (float(r["t"]), [np.array([float(r[f"{k}_{c}"]) for c in comps]) for k, comps in COLUMNS.items()],
                      float(r["solve_ms"]), float(r["step_ms"]), int(r["iterations"]), bool(int(r["ok"])))
        except (ValueError, TypeError, KeyError):
            if i == len(parsed) - 1:     # the last row a crash interrupted
                return rows, True
            raise
        t, vectors, solve_ms, step_ms, iterations, ok = values
        rows["t"].append(t)
        for k, v in zip(COLUMNS, vectors):
            rows[k].append(v)
        rows["solve_ms"].append(solve_ms)
        rows["step_ms"].append(step_ms)
        rows["iterations"].append(iterations)
        rows["ok"].append(ok)
        rows["fallback"].append(r["fallback"])
    return rows, cut
