"""`offboard plot FILE`: the paper-style figures from an MCAP recording or a report directory.

A recording is turned back into one Trace per (vehicle, controller); a report directory
(from `offboard experiment` or `offboard run --report`) is read from its CSVs. The PNGs
are the ones `write_report` draws (path_3d, errors, commands, disturbance_estimates,
solve_time)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from offboard.experiment.report import plot_traces
from offboard.telemetry import schema
from offboard.telemetry.recording import trace_from_csv, traces_from_recording


def register(sub) -> None:
    p = sub.add_parser("plot", help="figures from a recording (MCAP) or a report directory", description=__doc__)
    p.add_argument("file", type=Path, help="recording .mcap or report directory")
    p.add_argument("--out", type=Path, default=None, help="figure directory (default: next to FILE)")
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument("--all-phases", action="store_true",
                   help="recording: keep take-off, climb and hold steps too (default: the tracked scenario)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    src: Path = args.file
    if src.is_dir():
        csvs = sorted(src.glob("*.csv"))
        if not csvs:
            print(f"offboard plot: {src}: no CSV traces in this directory", file=sys.stderr)
            return 2
        traces = {p.stem: trace_from_csv(p) for p in csvs}
        out = args.out or src
    elif src.is_file():
        try:
            traces = traces_from_recording(src, args.prefix, phases=None if args.all_phases else ("track",))
        except Exception as exc:   # mcap raises its own errors for truncated / foreign files
            print(f"offboard plot: {src}: not a readable MCAP recording ({exc})", file=sys.stderr)
            return 2
        if not traces:
            print(f"offboard plot: {src}: no complete controller steps recorded", file=sys.stderr)
            return 2
        out = args.out or src.with_suffix("")
    else:
        print(f"offboard plot: {src}: no such file or directory", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    paths = plot_traces(out, traces)
    for name, tr in traces.items():
        print(f"  {name}: {len(tr)} steps")
    print(f"figures: {', '.join(str(p) for p in paths)}")
    return 0
