"""`offboard report DIR`: results.json and figures from what a flight that did not finish left.

`offboard run --report DIR` streams its rows to `DIR/<controller>.csv.part` while it flies and
writes results.json, `<controller>.csv` and the figures when it ends. A companion killed outright
(SIGKILL, power, OOM) ends nothing: DIR holds only the `.csv.part` (and `flight.json`, what the run
wrote at its start: scenario, vehicle file, link, the command bounds). This command turns those
leftovers into the report the flight would have written, from its complete rows, and says so:
every controller's entry has `stop_reason` "interrupted" and a `recovered` block (rows, the
file, whether a last row cut short was dropped), and `_meta.recovered` says it came from an
interrupted flight. What only the living process knew (stop message, link figures, timing) is
absent. `offboard plot DIR` does the same first when DIR has `.csv.part` files and no results.json.
A DIR that already has results.json is left alone.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from offboard.experiment.trace import HEADER

FLIGHT_STUB = "flight.json"
RECOVERED_NOTE = "recovered from an interrupted flight (the companion did not finish: killed or crashed)"


def register(sub) -> None:
    p = sub.add_parser(
        "report",
        help="results.json + figures from an interrupted flight's leftovers (<controller>.csv.part)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dir", type=Path, help="the flight's report directory (offboard run --report DIR)")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="vehicle file for the command bounds when DIR has no flight.json (default: the run's default)",
    )
    p.add_argument("--no-figures", action="store_true", help="results.json and the CSV only")
    p.set_defaults(func=main)


def write_flight_stub(report_dir: str | Path, meta: dict) -> None:
    """What `offboard run --report` knows at its start, for a later recovery (best effort)."""
    from offboard.experiment.report import write_json

    try:
        Path(report_dir).mkdir(parents=True, exist_ok=True)
        write_json(Path(report_dir) / FLIGHT_STUB, meta)
    except OSError:
        pass  # the flight's own report at the end says what a full disk cost


def leftovers(src: Path) -> list[Path]:
    """The `.csv.part` files of `src` with no finished `.csv` beside them, when it has no results.json."""
    if (src / "results.json").exists():
        return []
    return [p for p in sorted(src.glob("*.csv.part")) if not (src / p.name.removesuffix(".part")).exists()]


def _mu_max(stub: dict, config: Path | None, notes: list[str]):
    if config is None and stub.get("mu_max") is not None:
        return [float(v) for v in stub["mu_max"]]
    from offboard.config import DEFAULT_CONFIG, load_config

    path = config or (Path(stub["config"]) if stub.get("config") else DEFAULT_CONFIG)
    notes.append(f"command bounds from {path}")
    return load_config(path).controller.mu_max


def recover(src: Path, *, config: Path | None = None, figures: bool = True) -> tuple[dict, list[str]]:
    """Write results.json (+ the CSVs and figures) for `src`'s leftovers -> (results, note lines)."""
    from offboard.experiment.report import write_report
    from offboard.telemetry.recording import trace_from_csv

    parts = leftovers(src)
    if not parts:
        return {}, []
    try:
        stub = json.loads((src / FLIGHT_STUB).read_text())
    except (OSError, ValueError):
        stub = {}
    notes: list[str] = []
    traces, extra = {}, {}
    for part in parts:
        if part.read_text(errors="replace").partition("\n")[0].split(",") != list(HEADER):
            notes.append(f"{part.name}: not a trace spool (unexpected header); left alone")
            continue
        recovery: dict = {}
        trace = trace_from_csv(part, recovery)
        traces[trace.controller] = trace
        extra[trace.controller] = {
            "stop_reason": "interrupted",
            "stop_message": RECOVERED_NOTE,
            "recovered": {"from": part.name, "rows": recovery.get("rows", len(trace)), "cut_row": recovery["cut_row"]},
        }
        notes.append(
            f"{RECOVERED_NOTE}: {recovery.get('rows', len(trace))} rows from {part.name}"
            + ("; its last row, cut short, was dropped" if recovery.get("cut_row") else "")
        )
    if not traces:
        return {}, notes
    meta = dict(stub)
    meta.pop("mu_max", None)
    meta["recovered"] = RECOVERED_NOTE
    results = write_report(src, traces, _mu_max(stub, config, notes), meta, extra=extra, figures=figures)
    notes.append(f"wrote {src / 'results.json'}")
    return results, notes


def main(args: argparse.Namespace) -> int:
    src: Path = args.dir
    if not src.is_dir():
        print(f"offboard report: {src}: not a directory", file=sys.stderr)
        return 2
    if (src / "results.json").exists():
        print(f"offboard report: {src}: already has results.json (the flight finished); nothing to recover")
        return 0
    if not leftovers(src):
        print(f"offboard report: {src}: no <controller>.csv.part left by a flight", file=sys.stderr)
        return 2
    try:
        results, notes = recover(src, config=args.config, figures=not args.no_figures)
    except OSError as exc:
        print(f"offboard report: {src}: cannot write the report: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"offboard report: {src}: {note}", file=sys.stderr)
    if not results:
        return 2
    for name, r in results.items():
        rmse = r.get("pos_rmse_m")
        print(f"  {name}: {r['steps']} steps" + (f", position RMSE {rmse:.3f} m" if rmse is not None else ""))
    return 0
