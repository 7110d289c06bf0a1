"""Reference trajectories from CSV files: time, position and yaw, in the model frames.

    t_s,x_m,y_m,z_m,yaw_rad          header (any column order; '#' lines are comments)
    0.0,0.0,0.0,2.0,0.0              inertial ENU: x east, y north, z up (m), yaw CCW from east (rad)
    4.0,3.0,0.0,2.5,0.0

Each axis is a clamped C2 cubic spline through the rows (flightspec.reference.ClampedCubicSpline):
smooth position, velocity and acceleration for the NMPC's feed-forward, at rest at the first
and last row, held before and after. Yaw is unwrapped first, so 3.1 -> -3.1 turns 0.08 rad,
not a whole turn. Every error names the file, the line and the column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flightspec.reader import SpecError
from flightspec.reference import ClampedCubicSpline, Reference

COLUMNS = ("t_s", "x_m", "y_m", "z_m", "yaw_rad")
MIN_ROWS = 2
MAX_ROWS = 200_000


@dataclass(frozen=True)
class CsvTrajectory:
    reference: Reference
    times_s: np.ndarray  # (n,)
    points: np.ndarray  # (n, 4) [x, y, z, yaw unwrapped]
    source: str

    @property
    def start_eta(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self.points[0])

    @property
    def end_s(self) -> float:
        return float(self.times_s[-1])


def load_csv_trajectory(path: str | Path) -> CsvTrajectory:
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: trajectory file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read as UTF-8 text: {exc}") from None
    return parse_csv_trajectory(text, str(path))


def parse_csv_trajectory(text: str, source: str) -> CsvTrajectory:
    """The CSV body as `load_csv_trajectory` reads it (live input sends it as text);
    every error names `source`."""
    path = source
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise SpecError(f"{path}: empty; expected a header {','.join(COLUMNS)} and at least {MIN_ROWS} rows")
    header_line, header_text = lines[0]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise SpecError(
            f"{path}: line {header_line}: missing column(s) {', '.join(missing)} "
            f"(header has {', '.join(header) or 'nothing'}; expected {','.join(COLUMNS)})"
        )
    unknown = [h for h in header if h not in COLUMNS]
    if unknown or len(set(header)) != len(header):
        raise SpecError(
            f"{path}: line {header_line}: unknown or repeated column(s) "
            f"{', '.join(unknown) or 'repeated'}; expected exactly {','.join(COLUMNS)}"
        )
    where = {c: header.index(c) for c in COLUMNS}
    rows = lines[1:]
    if len(rows) < MIN_ROWS:
        raise SpecError(f"{path}: {len(rows)} data row(s); a trajectory needs at least {MIN_ROWS}")
    if len(rows) > MAX_ROWS:
        raise SpecError(f"{path}: {len(rows)} rows; at most {MAX_ROWS} are read")
    data = np.empty((len(rows), len(COLUMNS)))
    for i, (n, line) in enumerate(rows):
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise SpecError(f"{path}: line {n}: {len(cells)} values, the header has {len(header)}")
        for j, col in enumerate(COLUMNS):
            cell = cells[where[col]]
            try:
                value = float(cell)
            except ValueError:
                raise SpecError(f"{path}: line {n}, column {col}: not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise SpecError(f"{path}: line {n}, column {col}: must be finite, got {cell!r}")
            data[i, j] = value
        if i and data[i, 0] <= data[i - 1, 0]:
            raise SpecError(
                f"{path}: line {n}, column t_s: time {data[i, 0]:g} s does not increase "
                f"(previous row {data[i - 1, 0]:g} s); times must be strictly increasing"
            )
    t = data[:, 0]
    points = data[:, 1:].copy()
    points[:, 3] = np.unwrap(points[:, 3])
    axes = [ClampedCubicSpline.through(t, points[:, k]) for k in range(4)]
    return CsvTrajectory(Reference(*axes), t, points, source)


def with_trajectory(scenario, path: str | Path):
    """The scenario flown along a CSV trajectory: its reference replaced, the start at the
    first row (at rest) and the duration the last row's time (disturbance and [plant] kept)."""
    traj = load_csv_trajectory(path)
    return replace(
        scenario,
        reference=traj.reference,
        eta0=traj.start_eta,
        nu0=(0.0, 0.0, 0.0, 0.0),
        duration_s=max(traj.end_s, 1.0),
        name=f"{scenario.name}+{Path(path).stem}",
    )
