"""`offboard experiment`: the paper's section VIII in one process, every controller."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from offboard.config import DEFAULT_CONFIG, load_config
from offboard.commands.solver_option import add_solver_argument, apply_solver
from offboard.controllers import ALL_CONTROLLERS, ControllerKind
from offboard.experiment.report import format_table, write_report
from offboard.experiment.runner import RunSettings, run_closed_loop
from quadsim.spec import SpecError, load_scenario

DEFAULT_SCENARIO = DEFAULT_CONFIG.parent / "scenarios" / "paper.toml"


def parse_controllers(text: str) -> list[str]:
    if text == "all":
        return list(ALL_CONTROLLERS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in ALL_CONTROLLERS]
    if bad or not names:
        raise SpecError(f"--controllers: unknown controller {bad[0] if bad else text!r}; "
                        f"choose from {', '.join(ALL_CONTROLLERS)} or all")
    return names


def register(sub) -> None:
    p = sub.add_parser("experiment", help="run a scenario for several controllers in one process",
                       description=__doc__)
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML (default: paper)")
    p.add_argument("--trajectory", type=Path, default=None, metavar="CSV",
                   help="fly this CSV of t_s,x_m,y_m,z_m,yaw_rad (ENU) instead of the scenario's reference")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="vehicle/controller TOML")
    p.add_argument("--controllers", default="all", help="comma list or 'all' (%(default)s)")
    p.add_argument("--out", type=Path, default=Path("results/experiment"), help="report directory")
    p.add_argument("--duration", type=float, default=None, help="override the scenario duration (s)")
    p.add_argument("--cost", choices=("feedforward", "paper"), default=None, help="override the NMPC cost")
    add_solver_argument(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    config = apply_solver(load_config(args.config), args)
    if args.cost:
        from dataclasses import replace
        config = replace(config, controller=replace(config.controller, cost=args.cost))
    scenario = load_scenario(args.scenario, trajectory=args.trajectory)
    names = parse_controllers(args.controllers)
    traces = {}
    started = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        traces[name] = run_closed_loop(ControllerKind(name), config, scenario, RunSettings(args.duration))
        print(f"  {name:<13} {len(traces[name])} steps in {time.perf_counter() - t0:.1f} s", flush=True)
    meta = {"scenario": str(args.scenario), "config": str(args.config), "cost": config.controller.cost,
            "solver": config.controller.solver, "wall_s": round(time.perf_counter() - started, 2)}
    results = write_report(args.out, traces, config.controller.mu_max, meta, figures=not args.no_figures)
    print(f"\nscenario {scenario.name}, cost {config.controller.cost}, solver {config.controller.solver}")
    print(format_table(results))
    print(f"\nreport: {args.out}/results.json (+ CSV, PNG)")
    return 0
