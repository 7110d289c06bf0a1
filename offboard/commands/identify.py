"""`offboard identify LOG`: the 19 parameters xi of your vehicle from a recorded flight.

Fly config/scenarios/identify.toml (`offboard run --scenario config/scenarios/identify.toml
--controller nominal --report DIR`), then `offboard identify DIR/nominal.csv --out my.toml`.
Writes my.toml (the --config file with xi and [autopilot_response] dead time / lag replaced, acceleration
limits where the log reached them), my.fit.json and my.fit.png; prints which values came from the log
and which were kept from --config.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from flightspec import SpecError
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.identify import FitOptions, IdentifyOptions, identify, load_flight_log, validate
from offboard.identify.report import format_table, write_outputs
from offboard.progress import Progress


def _pair(text: str, name: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise SpecError(f"--{name}: expected two numbers 'A,B', got {text!r}")
    return values


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="identify xi (eq. 4-6) from a flight log",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        type=Path,
        help="flight CSV (`offboard run --report` / `offboard experiment --out`) or an `offboard record` .mcap",
    )
    p.add_argument(
        "--trace",
        default=None,
        metavar="NAME",
        help="MCAP with several flights: which one ('<vehicle> <controller>'); default: the only one",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_CONFIG,
        help="vehicle file: prior xi, offsets; copied to --out with xi replaced (%(default)s)",
    )
    p.add_argument("--out", type=Path, default=Path("identified.toml"), help="config to write (%(default)s)")
    p.add_argument(
        "--validate", type=Path, default=None, metavar="LOG2", help="a second log to check the model on (default: none)"
    )
    p.add_argument(
        "--offsets",
        default=None,
        metavar="A,B",
        help="point-of-interest offset (a, b) in m; default: the config's offset_m",
    )
    p.add_argument(
        "--window", default=None, metavar="T0,T1", help="use only t0 <= t <= t1 (s) of LOG (default: all of it)"
    )
    p.add_argument(
        "--cutoff",
        type=float,
        default=IdentifyOptions.cutoff_hz,
        metavar="HZ",
        help="filter half-power frequency (default %(default)s Hz): above the excitation",
    )
    p.add_argument(
        "--delay",
        type=float,
        default=None,
        metavar="S",
        help="input dead time to assume (s); default: estimated per axis",
    )
    p.add_argument(
        "--ridge",
        type=float,
        default=FitOptions.ridge,
        help="pull toward the prior, relative to one excited column (default %(default)g)",
    )
    p.add_argument("--no-figure", action="store_true", help="skip the PNG")
    p.add_argument("--force", action="store_true", help="replace an existing --out file and its fit report")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise SpecError(f"--cutoff: must be a positive frequency, got {args.cutoff}")
    if args.delay is not None and not (math.isfinite(args.delay) and 0 <= args.delay <= 1):
        raise SpecError(f"--delay: must be within 0-1 s, got {args.delay}")
    if not (math.isfinite(args.ridge) and args.ridge >= 0):
        raise SpecError(f"--ridge: must be >= 0, got {args.ridge}")
    config = load_config(args.config)
    offset_ab = _pair(args.offsets, "offsets") if args.offsets else tuple(config.vehicle.offset_m[:2])
    window = _pair(args.window, "window") if args.window else None
    if args.out.exists() and not args.force:
        raise SpecError(
            f"--out {args.out}: exists; pick another name or add --force to replace it (and its .fit.json / .fit.png)"
        )
    log = load_flight_log(args.log, window, args.trace)
    if args.cutoff >= 0.5 / log.dt_s:
        raise SpecError(f"--cutoff: {args.cutoff:g} Hz is above the log's Nyquist frequency {0.5 / log.dt_s:g} Hz")
    options = IdentifyOptions(cutoff_hz=args.cutoff, delay_s=args.delay, fit=FitOptions(ridge=args.ridge))
    progress = Progress()
    with progress.step(
        f"identifying xi from {log.samples} samples", detail="dead time searched per axis" if args.delay is None else ""
    ):
        ident = identify(log, config.vehicle.xi, offset_ab, options)
    validation = validate(load_flight_log(args.validate, trace=args.trace), ident, options) if args.validate else None
    meta = {"command": "offboard identify", "config_in": str(args.config), "ridge": args.ridge}
    offset_m = None
    if args.offsets and tuple(offset_ab) != tuple(config.vehicle.offset_m[:2]):
        offset_m = (*offset_ab, config.vehicle.offset_m[2])
    try:
        report = write_outputs(
            args.out,
            Path(args.config).read_text(),
            ident,
            validation,
            meta,
            figure=not args.no_figure,
            offset_m=offset_m,
            prior_response=config.vehicle.response,
        )
    except ValueError as exc:
        raise SpecError(f"{args.config}: cannot write xi into it: {exc}") from None
    written = load_config(args.out)  # what we hand over must load
    if any(abs(a - b) > 1e-5 * max(1.0, abs(b)) for a, b in zip(written.vehicle.xi, ident.fit.xi)) or tuple(
        written.vehicle.offset_m[:2]
    ) != tuple(offset_ab):
        raise SpecError(f"{args.out}: written xi does not read back; the input config's layout is unusual")
    print(
        f"log {log.source}: {log.samples} samples at {1 / log.dt_s:.1f} Hz, {log.duration_s:.1f} s; "
        f"fit on {ident.signals.n} filtered samples, condition number {report['condition_number']:.3g}"
    )
    for note in log.notes:
        print(f"note: {note}")
    print(format_table(report))
    fitted = [f"xi{j + 1}" for j in range(len(ident.fit.xi)) if ident.fit.identifiable[j]]
    print(
        f"\nwritten to {args.out}: xi from the log for {', '.join(fitted) or 'none'}; "
        f"kept from {args.config}: {', '.join(report['not_identifiable']) or 'none'}"
    )
    print(
        f"\nconfig: {args.out}\nreport: {report['outputs']['report']}"
        + (f" (+ {report['outputs']['figure']})" if "figure" in report["outputs"] else "")
    )
    return 0
