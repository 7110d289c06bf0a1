"""`offboard plot FILE`: the paper-style figures from an MCAP recording or a report directory.

A recording is turned back into one Trace per (vehicle, controller); a report directory
(from `offboard experiment` or `offboard run --report`) is read from its CSVs. What a crash
leaves is read too, and said so: a recording without its footer (a killed `offboard record`)
up to its last complete chunk, a `<controller>.csv.part` (a killed `offboard run --report`)
up to its last complete row, and a folder holding only such a `.csv.part` and no results.json
gets its results.json first (as `offboard report DIR` writes it, marked recovered). The PNGs
are the ones `write_report` draws (path_3d, errors, commands, disturbance_estimates, solve_time).
They go to --out, by default results/plot/<name of FILE>/, and never replace earlier figures
without --force."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from offboard.commands.output_dir import FIGURE_FILES, add_force_argument, check_writable
from offboard.commands.report import leftovers, recover
from offboard.experiment.report import plot_traces
from offboard.telemetry import schema
from offboard.telemetry.recording import trace_from_csv, traces_from_recording

DEFAULT_ROOT = Path("results/plot")


def register(sub) -> None:
    p = sub.add_parser("plot", help="figures from a recording (MCAP) or a report directory", description=__doc__)
    p.add_argument("file", type=Path, help="recording .mcap or report directory")
    p.add_argument("--out", type=Path, default=None, help=f"figure directory (default: {DEFAULT_ROOT}/<name of FILE>)")
    add_force_argument(p)
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument(
        "--all-phases",
        action="store_true",
        help="recording: keep take-off, climb and hold steps too (default: the tracked scenario)",
    )
    p.set_defaults(func=main)


def default_out(src: Path) -> Path:
    name = src.resolve().name if src.is_dir() else src.name.removesuffix(".mcap")
    return DEFAULT_ROOT / name


def report_traces(src: Path) -> tuple[dict, list[str]]:
    """The traces of a report directory, and a line per crash leftover it recovered.
    A finished `<name>.csv` wins over a `<name>.csv.part` of the same controller."""
    files = {p.name.removesuffix(".csv"): p for p in sorted(src.glob("*.csv"))}
    for part in sorted(src.glob("*.csv.part")):
        files.setdefault(part.name.removesuffix(".csv.part"), part)
    order = []
    try:  # the report's own controller order (results.json), then the rest by name
        order = [k for k in json.loads((src / "results.json").read_text()) if not k.startswith("_")]
    except (OSError, ValueError):
        pass
    traces, notes = {}, []
    for name, path in sorted(
        files.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order else len(order), kv[0])
    ):
        recovery = {}
        traces[name] = trace_from_csv(path, recovery)
        if recovery:
            notes.append(
                f"recovered {recovery['rows']} rows from {path.name}, left by a flight that did not finish"
                + ("; its last row, cut short, was dropped" if recovery["cut_row"] else "")
            )
    return traces, notes


def main(args: argparse.Namespace) -> int:
    src: Path = args.file
    if not src.exists():
        print(f"offboard plot: {src}: no such file or directory", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else default_out(src)
    check_writable(out, "--out", args.force, FIGURE_FILES)  # before reading anything
    if src.is_dir():
        recovered: list[str] = []
        if leftovers(src):  # only a killed flight's .csv.part: its results.json first (offboard report)
            try:
                recovered = recover(src, figures=False)[1]
            except OSError as exc:
                print(f"offboard plot: {src}: cannot write results.json for the leftovers: {exc}", file=sys.stderr)
        traces, notes = report_traces(src)
        notes = recovered + notes
        if not traces:
            print(f"offboard plot: {src}: no CSV traces (*.csv, *.csv.part) in this directory", file=sys.stderr)
            return 2
    else:
        recovery: dict = {}
        try:
            traces = traces_from_recording(
                src, args.prefix, phases=None if args.all_phases else ("track",), recovery=recovery
            )
        except Exception as exc:  # mcap raises its own errors for foreign files
            print(f"offboard plot: {src}: not a readable MCAP recording ({type(exc).__name__}: {exc})", file=sys.stderr)
            return 2
        notes = (
            [
                f"recovered {recovery['messages']} messages from a recording without its footer (the recorder "
                f"did not finish it: {recovery['stopped']})"
            ]
            if recovery
            else []
        )
        if not traces:
            for note in notes:
                print(f"offboard plot: {src}: {note}", file=sys.stderr)
            print(f"offboard plot: {src}: no complete controller steps recorded", file=sys.stderr)
            return 2
    for note in notes:
        print(f"offboard plot: {src}: {note}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    paths = plot_traces(out, traces)
    for name, tr in traces.items():
        print(f"  {name}: {len(tr)} steps")
    print(f"figures: {', '.join(str(p) for p in paths)}")
    return 0
