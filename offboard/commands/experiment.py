"""`offboard experiment`: the paper's section VIII in one process, every controller."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from flightspec import SpecError, load_scenario
from offboard.commands.output_dir import add_force_argument, check_writable
from offboard.commands.solver_option import add_solver_argument, apply_solver
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.controllers import ALL_CONTROLLERS, ControllerKind, ControlStack
from offboard.experiment.report import TABLE_LEGEND, format_table, write_report
from offboard.experiment.runner import RunSettings, run_closed_loop
from offboard.progress import Progress, build_note, solver_step

DEFAULT_SCENARIO = DEFAULT_CONFIG.parent / "scenarios" / "paper.toml"


def parse_controllers(text: str) -> list[str]:
    if text == "all":
        return list(ALL_CONTROLLERS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in ALL_CONTROLLERS]
    if bad or not names:
        raise SpecError(
            f"--controllers: unknown controller {bad[0] if bad else text!r}; "
            f"choose from {', '.join(ALL_CONTROLLERS)} or all"
        )
    return names


def register(sub) -> None:
    p = sub.add_parser("experiment", help="run a scenario for several controllers in one process", description=__doc__)
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML")
    p.add_argument(
        "--trajectory",
        type=Path,
        default=None,
        metavar="CSV",
        help="fly this CSV of t_s,x_m,y_m,z_m,yaw_rad (ENU) instead of the scenario's reference "
        "(default: the scenario's own reference)",
    )
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="vehicle/controller TOML")
    p.add_argument("--controllers", default="all", help=f"comma list of {', '.join(ALL_CONTROLLERS)}, or 'all'")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("results/experiment"),
        help="report directory (refused if it holds an earlier report, unless --force)",
    )
    add_force_argument(p)
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="seconds to fly (default: the scenario's duration)"
    )
    p.add_argument(
        "--cost",
        choices=("feedforward", "paper"),
        default=None,
        help="NMPC cost (default: the config's [controller] cost)",
    )
    add_solver_argument(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--json", action="store_true", help="print results.json on stdout instead of the table; no progress on stderr"
    )
    p.set_defaults(func=main)


def check_duration(duration_s: float | None, dt_s: float) -> None:
    """--duration must give at least two control periods (a shorter flight has no metrics)."""
    if duration_s is None:
        return
    if not math.isfinite(duration_s) or duration_s < 2 * dt_s:
        raise SpecError(
            f"--duration: must be a number of seconds >= {2 * dt_s:.3g} (two control periods), got {duration_s:g}"
        )


def main(args: argparse.Namespace) -> int:
    # everything is checked before the first file is written
    config = apply_solver(load_config(args.config), args)
    check_duration(args.duration, config.controller.dt)
    if args.cost:
        config = replace(config, controller=replace(config.controller, cost=args.cost))
    scenario = load_scenario(args.scenario, trajectory=args.trajectory)
    names = parse_controllers(args.controllers)
    check_writable(args.out, "--out", args.force)
    progress = Progress(enabled=not args.json)
    solver = config.controller.solver
    with solver_step(progress, solver) as outcome:
        # builds (and for -jit compiles and caches) the solver every controller below loads
        stack = ControlStack(
            ControllerKind(names[0]),
            config.vehicle,
            config.controller,
            scenario.reference,
            oracle_disturbance=scenario.disturbance.value,
        )
        outcome.text = build_note(stack.nmpc.solver)
    traces = {}
    started = time.perf_counter()
    per_step_s = None
    duration = args.duration if args.duration is not None else scenario.duration_s
    steps = int(round(duration / config.controller.dt))
    for i, name in enumerate(names, start=1):
        t0 = time.perf_counter()
        with progress.step(
            f"flying {name} ({i}/{len(names)}, {steps} steps)",
            estimate_s=None if per_step_s is None else per_step_s * steps,
        ):
            traces[name] = run_closed_loop(ControllerKind(name), config, scenario, RunSettings(args.duration))
        per_step_s = (time.perf_counter() - t0) / max(len(traces[name]), 1)
    meta = {
        "scenario": str(args.scenario),
        "config": str(args.config),
        "cost": config.controller.cost,
        "solver": config.controller.solver,
        "wall_s": round(time.perf_counter() - started, 2),
    }
    with progress.step("writing the report" + ("" if args.no_figures else " and figures")):
        results = write_report(args.out, traces, config.controller.mu_max, meta, figures=not args.no_figures)
    if args.json:
        json.dump({**results, "_meta": meta}, sys.stdout, indent=2, allow_nan=True)
        sys.stdout.write("\n")
        return 0
    print(f"\nscenario {scenario.name}, cost {config.controller.cost}, solver {config.controller.solver}")
    print(format_table(results))
    print(TABLE_LEGEND)
    print(f"\nreport: {args.out}/results.json (+ CSV, PNG)")
    return 0
