"""Reading a recorded flight for identification: the Trace CSV of `offboard experiment` /
`offboard run --report` (offboard/experiment/trace.py), validated before any math.

An `offboard record` MCAP file (telemetry) is read through offboard.telemetry.recording.

What identification takes from a log: t [s], eta [m, m, m, rad] ENU, nu measured
[m/s, m/s, m/s, rad/s] body FLU, and mu, the command actually sent [m/s, m/s, m/s, rad/s]
(mu_mu_* columns). The disturbance columns are ignored: an identification flight is
assumed calm (d = 0 in eq. 40), since any d would be read as model error.

Errors are LogError (a SpecError: the CLI prints it and exits 2), naming file and problem.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightspec import SpecError
from offboard.experiment.trace import AXES, MU, VEL

ETA_COLUMNS = tuple(f"eta_{a}" for a in AXES)
NU_COLUMNS = tuple(f"nu_{v}" for v in VEL)
MU_COLUMNS = tuple(f"mu_{m}" for m in MU)
REQUIRED = ("t", *ETA_COLUMNS, *NU_COLUMNS, *MU_COLUMNS)
OPTIONAL = ("step_ms",)  # compute time before the command went out (offboard run)
UNITS = {
    "t": "s",
    **dict(zip(ETA_COLUMNS, ("m", "m", "m", "rad"))),
    **dict(zip(NU_COLUMNS, ("m/s", "m/s", "m/s", "rad/s"))),
    **dict(zip(MU_COLUMNS, ("m/s", "m/s", "m/s", "rad/s"))),
}
# a unit written into a column name (eta_psi_deg, t_ms) or into a "# units:" line
_UNIT_SUFFIX = re.compile(r"^(?P<base>.+?)_(?P<unit>deg|degs|deg_s|ms|us|ns|mm|cm|km|ft|rpm|s|m|rad|m_s|rad_s)$")
_UNIT_WORDS = {
    "s": "s",
    "sec": "s",
    "m": "m",
    "rad": "rad",
    "m/s": "m/s",
    "m_s": "m/s",
    "rad/s": "rad/s",
    "rad_s": "rad/s",
}
GAP_FACTOR = 5.0  # a time step this many times the median splits the log into segments
JITTER_LIMIT = 0.25  # steps further than this fraction from the median: resampled onto a uniform grid


class LogError(SpecError):
    """A flight log that cannot be used for identification; the message says why."""


@dataclass(frozen=True)
class FlightLog:
    """Uniformly sampled segments of one flight: arrays (n, 4) per segment, dt_s shared."""

    source: str
    dt_s: float
    segments: tuple[Segment, ...]
    notes: tuple[str, ...] = ()

    @property
    def samples(self) -> int:
        return sum(len(s.t) for s in self.segments)

    @property
    def duration_s(self) -> float:
        return sum(s.t[-1] - s.t[0] for s in self.segments)


@dataclass(frozen=True)
class Segment:
    """Uniform samples t, eta, nu; the command as sent: mu_values[j] acting from mu_edges_s[j]
    (the log's own, possibly irregular, times) to the next edge."""

    t: np.ndarray  # (n,) s, uniform
    eta: np.ndarray  # (n, 4) ENU
    nu: np.ndarray  # (n, 4) body FLU, measured
    mu_edges_s: np.ndarray  # (m,) s, increasing
    mu_values: np.ndarray  # (m, 4)


def _units_line(path: Path, line: str) -> None:
    """'# units: t=s eta_psi=rad ...' -> LogError for any unit the format does not use."""
    body = line.lstrip("#").strip()
    if not body.lower().startswith("units"):
        return
    for item in body.split(":", 1)[-1].replace(",", " ").split():
        if "=" not in item:
            continue
        col, unit = item.split("=", 1)
        want = UNITS.get(col)
        if want is None:
            group = [c for c in UNITS if c.startswith(col + "_")]
            wants = {UNITS[c] for c in group}
            if len(wants) == 1:
                want = wants.pop()
        if want is not None and _UNIT_WORDS.get(unit.strip().lower()) != want:
            raise LogError(
                f"{path}: units header: {col} is in {unit!r}, the trace format needs {want}; "
                "convert the log (yaw in rad, rates in rad/s, time in s)"
            )


def _check_header(path: Path, header: list[str]) -> None:
    for name in header:
        m = _UNIT_SUFFIX.match(name)
        if m and m.group("base") in UNITS and name not in UNITS:
            want = UNITS[m.group("base")]
            raise LogError(
                f"{path}: column {name!r}: carries the unit {m.group('unit')!r}; the trace format has "
                f"{m.group('base')!r} in {want}: convert it and name the column {m.group('base')!r}"
            )
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise LogError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(need {', '.join(REQUIRED)}; write logs with `offboard run --report` or "
            "`offboard experiment --out`)"
        )


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """The REQUIRED columns of a Trace CSV as float arrays, in file order (no validation of values)."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: file not found")
    try:
        with path.open(newline="") as fh:
            lines = [ln for ln in fh]
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: cannot read: {exc}") from None
    if path.name.endswith(".part") and lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # a flight's spool cut by a crash: its last row is incomplete
    comments = [ln for ln in lines if ln.startswith("#")]
    for ln in comments:
        _units_line(path, ln)
    rows = list(csv.reader(ln for ln in lines if not ln.startswith("#") and ln.strip()))
    if not rows:
        raise LogError(f"{path}: empty file (no header)")
    header = [h.strip() for h in rows[0]]
    _check_header(path, header)
    index = {name: header.index(name) for name in REQUIRED + tuple(c for c in OPTIONAL if c in header)}
    data = {name: np.empty(len(rows) - 1) for name in index}
    for r, row in enumerate(rows[1:], start=2):
        for name, i in index.items():
            try:
                data[name][r - 2] = float(row[i])
            except (IndexError, ValueError):
                cell = row[i] if i < len(row) else "<missing>"
                raise LogError(f"{path}: line {r}: column {name}: not a number: {cell!r}") from None
    return data


def _nan_rows(path, data: dict[str, np.ndarray]) -> None:
    bad = np.zeros(len(data["t"]), bool)
    cols = []
    for name in REQUIRED:
        nan = ~np.isfinite(data[name])
        if nan.any():
            cols.append(name)
        bad |= nan
    if bad.any():
        lines = np.flatnonzero(bad) + 2
        shown = ", ".join(str(v) for v in lines[:5]) + (" ..." if len(lines) > 5 else "")
        raise LogError(
            f"{path}: {len(lines)} row(s) with NaN/inf in {', '.join(cols)} (lines {shown}); "
            "remove them or cut the log: identification needs every sample"
        )


def _plausible_units(path, t, eta, nu) -> None:
    """Yaw in degrees shows as a yaw that moves ~57x faster than the logged yaw rate (eta_psi
    may be unwrapped: the in-process experiment does not wrap it); a yaw rate in deg/s as
    values no multirotor reaches in rad/s."""
    if np.nanmax(np.abs(nu[:, 3])) > 20.0:
        raise LogError(
            f"{path}: nu_w reaches {np.nanmax(np.abs(nu[:, 3])):.0f}: yaw rate looks like deg/s; "
            "the trace format has rad/s"
        )
    dpsi = np.abs(np.diff(eta[:, 3]))
    rate = np.abs(nu[:-1, 3]) * np.diff(t)
    turning = rate > 0.05 * np.diff(t)
    if turning.sum() > 10 and np.median(dpsi[turning]) > 10 * np.median(rate[turning]):
        raise LogError(
            f"{path}: eta_psi changes {np.median(dpsi[turning]) / np.median(rate[turning]):.0f}x faster "
            "than nu_w says: yaw looks like degrees; the trace format has yaw in rad"
        )


def flight_log(
    source: str, t, eta, nu, mu, min_samples: int = 60, sent_s=None, notes: tuple[str, ...] = ()
) -> FlightLog:
    """Validate arrays and cut them into uniformly sampled segments (pure; no file access).

    sent_s: when each command went out (default t: the in-process experiment applies it at t)."""
    t = np.asarray(t, float)
    eta, nu, mu = (np.asarray(a, float).reshape(len(t), 4) for a in (eta, nu, mu))
    sent = t.copy() if sent_s is None else np.maximum.accumulate(np.asarray(sent_s, float))
    if len(t) < min_samples:
        raise LogError(f"{source}: only {len(t)} samples; identification needs at least {min_samples}")
    steps = np.diff(t)
    back = np.flatnonzero(steps <= 0)
    if back.size:
        i = back[0]
        raise LogError(
            f"{source}: time is not strictly increasing: t = {t[i]:.4f} s then {t[i + 1]:.4f} s "
            f"(rows {i + 2} and {i + 3}); sort the log or cut it at the jump"
        )
    dt = float(np.median(steps))
    if not (1e-4 <= dt <= 1.0):
        raise LogError(f"{source}: median time step {dt:g}: t must be in seconds at 1 Hz - 10 kHz")
    _plausible_units(source, t, eta, nu)
    notes = list(notes)
    cuts = np.flatnonzero(steps > GAP_FACTOR * dt) + 1
    # the mean step within segments: t printed to 0.1 ms makes single steps (and their median) off by ~0.1 %
    dt = float(np.mean(steps[steps <= GAP_FACTOR * dt]))
    if cuts.size:
        notes.append(
            f"{cuts.size} gap(s) longer than {GAP_FACTOR:g} x {dt * 1e3:.1f} ms: log split into "
            f"{cuts.size + 1} segments"
        )
    segments = []
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(t)]):
        seg_t = t[lo:hi]
        if len(seg_t) < 2:
            continue
        seg = Segment(seg_t, eta[lo:hi], nu[lo:hi], sent[lo:hi], mu[lo:hi])
        jitter = np.max(np.abs(np.diff(seg_t) - dt)) / dt
        if jitter > JITTER_LIMIT:
            seg = _resample(seg, dt)
            notes.append(
                f"segment at t = {seg_t[0]:.2f} s: step jitter {jitter * 100:.0f} % of dt, eta and nu "
                "resampled onto a uniform grid (linear); the command keeps its own times"
            )
        segments.append(seg)
    return FlightLog(str(source), dt, tuple(segments), tuple(notes))


def _resample(seg: Segment, dt: float) -> Segment:
    t = np.arange(seg.t[0], seg.t[-1] + 1e-9, dt)
    lin = lambda a: np.stack([np.interp(t, seg.t, a[:, i]) for i in range(4)], axis=1)  # noqa: E731
    eta = lin(seg.eta)
    psi = np.unwrap(seg.eta[:, 3])
    eta[:, 3] = np.angle(np.exp(1j * np.interp(t, seg.t, psi)))
    return Segment(t, eta, lin(seg.nu), seg.mu_edges_s, seg.mu_values)


def read_mcap(path: str | Path, trace: str | None = None) -> tuple[dict[str, np.ndarray], tuple[str, ...]]:
    """The tracked steps of one (vehicle, controller) of an `offboard record` MCAP file, as the
    REQUIRED columns. Several in the file: `trace` names one ('<vehicle> <controller>')."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: file not found")
    try:
        from offboard.telemetry.recording import traces_from_recording

        recovery: dict = {}
        traces = traces_from_recording(path, recovery=recovery)
    except ImportError as exc:
        raise LogError(f"{path}: reading MCAP recordings needs the telemetry extras ({exc})") from None
    except Exception as exc:  # a truncated or foreign file: say so, not a traceback
        raise LogError(f"{path}: not a readable MCAP recording: {exc}") from None
    if not traces:
        raise LogError(f"{path}: no complete controller steps in this recording")
    if trace is None and len(traces) > 1:
        raise LogError(f"{path}: {len(traces)} flights recorded ({', '.join(sorted(traces))}); pick one with --trace")
    name = trace if trace is not None else next(iter(traces))
    if name not in traces:
        raise LogError(f"{path}: no flight {name!r} (recorded: {', '.join(sorted(traces))})")
    tr = traces[name]
    data = {"t": tr.array("t")}
    for cols, key in ((ETA_COLUMNS, "eta"), (NU_COLUMNS, "nu"), (MU_COLUMNS, "mu")):
        arr = tr.array(key)
        for i, c in enumerate(cols):
            data[c] = arr[:, i]
    notes = (f"MCAP recording, flight {name!r}: each command taken as acting from its step's time",)
    if recovery:
        notes += (
            f"recovered {recovery['messages']} messages from a recording without its footer (the recorder "
            f"did not finish it: {recovery['stopped']})",
        )
    return data, notes


def load_flight_log(
    path: str | Path, window_s: tuple[float, float] | None = None, trace: str | None = None
) -> FlightLog:
    """Read and validate a Trace CSV (or an `offboard record` .mcap); `window_s` keeps
    t0 <= t <= t1 only."""
    if Path(path).suffix.lower() == ".mcap":
        data, mcap_notes = read_mcap(path, trace)
        _nan_rows(path, data)
        sent, notes = data["t"].copy(), mcap_notes
    else:
        data = read_csv(path)
        _nan_rows(path, data)
        sent, notes = _send_times(Path(path), data)
        if Path(path).name.endswith(".csv.part"):
            notes = (
                *notes,
                f"recovered {len(data['t'])} complete rows from a flight's spool that a crash left "
                "(.csv.part); a last row cut short is dropped",
            )
    t = data["t"]
    eta = np.stack([data[c] for c in ETA_COLUMNS], axis=1)
    nu = np.stack([data[c] for c in NU_COLUMNS], axis=1)
    mu = np.stack([data[c] for c in MU_COLUMNS], axis=1)
    if window_s is not None:
        keep = (t >= window_s[0]) & (t <= window_s[1])
        if not keep.any():
            raise LogError(
                f"{path}: no samples in the window {window_s[0]:g}-{window_s[1]:g} s (log spans {t[0]:g}-{t[-1]:g} s)"
            )
        t, eta, nu, mu, sent = t[keep], eta[keep], nu[keep], mu[keep], sent[keep]
    return flight_log(str(path), t, eta, nu, mu, sent_s=sent, notes=notes)


def _send_times(path: Path, data: dict) -> tuple[np.ndarray, tuple[str, ...]]:
    """`offboard run` logs the tick time t and sends the command step_ms (wall) later; its
    results.json next to the CSV gives the speedup. Other logs: the command acts at t."""
    meta_path = path.parent / "results.json"
    if "step_ms" not in data or not meta_path.is_file():
        return data["t"].copy(), ()
    try:
        meta = json.loads(meta_path.read_text()).get("_meta", {})
    except (OSError, ValueError):
        return data["t"].copy(), ()
    if meta.get("command") != "offboard run":
        return data["t"].copy(), ()
    speedup = float(meta.get("speedup") or 1.0)
    step = np.nan_to_num(data["step_ms"], nan=0.0)
    return data["t"] + step * speedup / 1e3, (
        f"offboard run log: each command taken as sent step_ms x speedup {speedup:g} after its tick (results.json)",
    )
