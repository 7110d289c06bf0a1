"""A time series of one flight: what was measured, referenced, commanded and estimated.

One format for `offboard experiment` (in-process) and `offboard run` (over MAVLink),
so metrics, CSV and figures are computed by the same code."""

from __future__ import annotations

import csv
import queue
import threading
from pathlib import Path

import numpy as np

AXES = ("x", "y", "z", "psi")
VEL = ("ul", "um", "un", "w")
MU = ("mu_x", "mu_y", "mu_z", "mu_yaw")

# column name -> width; the CSV has one column per component, e.g. eta_x, eta_ref_psi
COLUMNS = {
    "eta": AXES,
    "nu": VEL,
    "eta_ref": AXES,
    "mu": MU,
    "mu_nmpc": MU,
    "mu_adaptive": MU,
    "d_true": MU,
    "d_hat_observer": MU,
    "d_hat_adaptive": MU,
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
    the rows are read back once, when a report asks for them.

    The spool is written by its own thread: a disk that stalls (writeback throttling held one
    control period for ~1 s once, long enough for PX4 to leave OFFBOARD) or fills up never holds
    the control loop. A failure is seen in `spool_error` once the writer met it (`close()` waits).
    Rows go to the writer FLUSH_EVERY at a time, the batch it writes and flushes: one thread
    wake-up per second of flight instead of one per row (each costs the flying thread the GIL)."""

    FLUSH_EVERY = 30  # rows

    def __init__(self, controller: str, dt: float, spool: str | Path | None = None):
        self.controller = controller
        self.dt = dt
        self._rows = _empty_rows()
        self._spool = Path(spool) if spool is not None else None
        self._writer: _SpoolWriter | None = None
        self._lock = threading.Lock()
        self._count = 0
        self._batch: list[dict] = []  # rows not yet handed to the writer
        self._loaded = False
        self.spool_error: OSError | None = None  # the spool failed (full disk): rows kept in memory since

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
            "t": float(t),
            "eta": np.asarray(eta, float).copy(),
            "nu": np.asarray(nu, float).copy(),
            "eta_ref": np.asarray(step.eta_ref, float).copy(),
            **{
                key: np.asarray(getattr(step, key), float).copy()
                for key in ("mu", "mu_nmpc", "mu_adaptive", "d_hat_observer", "d_hat_adaptive")
            },
            "xi_hat": xi_hat.copy() if xi_hat.size == 12 else np.full(12, np.nan),
            "d_true": np.full(4, np.nan) if d_true is None else np.asarray(d_true, float).copy(),
            "solve_ms": float(step.solve_ms),
            "step_ms": float(step_ms),
            "iterations": int(step.iterations),
            "ok": bool(step.ok),
            "fallback": step.fallback.value if hasattr(step.fallback, "value") else str(step.fallback),
        }
        with self._lock:
            self._count += 1
            if self._spool is None or self._loaded:
                for key, value in row.items():
                    self._rows[key].append(value)
                return
            self._batch.append(row)
            if len(self._batch) >= self.FLUSH_EVERY:
                self._hand_over()

    def _hand_over(self) -> None:
        """(Holding the lock.) The pending rows to the writer thread, started with the first."""
        if self._writer is None:
            self._writer = _SpoolWriter(self, self._spool)
        self._writer.queue.put(self._batch)
        self._batch = []

    def _spool_failed(self, exc: OSError, flushed: int, unflushed: list[dict]) -> None:
        """(The writer thread, holding the lock.) Keep flying on a full or vanished disk: the rows
        flushed to the file are read back, the later ones (written but unflushed, or still queued)
        come from memory, and memory holds the rest."""
        self.spool_error = exc
        try:  # a regular file only: a device (/dev/full in the tests) would read forever
            rows = read_rows(self._spool) if self._spool.is_file() else _empty_rows()
        except (OSError, ValueError, KeyError):
            rows = _empty_rows()
        self._rows = {k: v[:flushed] for k, v in rows.items()}
        self._loaded = True
        for row in unflushed + self._batch:
            for key, value in row.items():
                self._rows[key].append(value)
        self._batch = []
        self._count = len(self._rows["t"])

    def close(self) -> None:
        """Flush and close the spool file, waiting for its writer (rows stay readable)."""
        with self._lock:
            if self._batch and not self._loaded:
                self._hand_over()
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.queue.put(_CLOSE)
            writer.join()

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


_CLOSE = object()


class _SpoolWriter(threading.Thread):
    """Writes a Trace's queued batches of rows to its spool CSV, flushing after each batch."""

    def __init__(self, trace: Trace, path: Path):
        super().__init__(name="trace-spool", daemon=True)
        self.trace = trace
        self.path = path
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.start()

    def run(self) -> None:
        fh = writer = None
        flushed, unflushed = 0, []
        try:
            while (batch := self.queue.get()) is not _CLOSE:
                unflushed.extend(batch)
                if fh is None:
                    self.path.parent.mkdir(parents=True, exist_ok=True)
                    fh = self.path.open("w", newline="")
                    writer = csv.writer(fh)
                    writer.writerow(HEADER)
                writer.writerows(_format(row) for row in batch)
                fh.flush()
                flushed, unflushed = flushed + len(unflushed), []
            if fh is not None:
                fh.close()
        except OSError as exc:
            if fh is not None:
                try:
                    fh.close()
                except OSError:
                    pass
            with self.trace._lock:  # no row can join the queue meanwhile: what is in it is all
                rest = []
                while True:
                    try:
                        item = self.queue.get_nowait()
                    except queue.Empty:
                        break
                    if item is not _CLOSE:
                        rest.extend(item)
                self.trace._spool_failed(exc, flushed, unflushed + rest)


def _format(row: dict) -> list:
    out = [f"{row['t']:.4f}"]
    for k in COLUMNS:
        out += [f"{v:.6g}" for v in row[k]]
    return out + [f"{row['solve_ms']:.4f}", f"{row['step_ms']:.4f}", row["iterations"], int(row["ok"]), row["fallback"]]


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
            values = (
                float(r["t"]),
                [np.array([float(r[f"{k}_{c}"]) for c in comps]) for k, comps in COLUMNS.items()],
                float(r["solve_ms"]),
                float(r["step_ms"]),
                int(r["iterations"]),
                bool(int(r["ok"])),
            )
        except (ValueError, TypeError, KeyError):
            if i == len(parsed) - 1:  # the last row a crash interrupted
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
