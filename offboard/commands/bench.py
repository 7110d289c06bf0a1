"""`offboard bench`: the paper's closed loop flown by every solver in one process, side by side.

The loops advance in lockstep (one control period of each solver in turn), so a load
spike on a shared machine lands on all of them alike; compare medians and ratios.
IPOPT in the paper's configuration is always the baseline row.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flightspec import SpecError, load_scenario
from offboard.config import DEFAULT_CONFIG, OffboardConfig, load_config
from offboard.controllers import ALL_CONTROLLERS, ControllerKind, ControlStack
from offboard.controllers.nmpc import Fallback
from offboard.controllers.solvers import SOLVERS
from offboard.experiment.metrics import percentiles, summarize
from offboard.experiment.runner import ClosedLoop, RunSettings

DEFAULT_SCENARIO = DEFAULT_CONFIG.parent / "scenarios" / "paper.toml"
SATURATED_SCENARIO = DEFAULT_CONFIG.parent / "scenarios" / "saturation-paper-x1.5.toml"
BASELINE = "ipopt"


def parse_solvers(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in SOLVERS]
    if bad or not names:
        raise SpecError(f"--solvers: unknown solver {bad[0] if bad else text!r}; choose from {', '.join(SOLVERS)}")
    # the baseline first, always present, no duplicates
    return [BASELINE] + [n for n in dict.fromkeys(names) if n != BASELINE]


def register(sub) -> None:
    p = sub.add_parser(
        "bench", help="benchmark the NMPC solvers side by side on the paper's closed loop", description=__doc__
    )
    p.add_argument("--solvers", default=",".join(SOLVERS), help="comma list (%(default)s); ipopt is always added")
    p.add_argument("--steps", type=int, default=None, help="control periods per solver (default: the whole scenario)")
    p.add_argument("--controller", default="adaptive_mod", choices=ALL_CONTROLLERS, help="controller (%(default)s)")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML (default: paper)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="vehicle/controller TOML")
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON here (default: printed only)")
    p.add_argument(
        "--saturated",
        type=Path,
        nargs="?",
        const=SATURATED_SCENARIO,
        default=None,
        metavar="FILE",
        help="also fly a scenario where the command bounds bind (default: "
        "saturation-paper-x1.5) and report it alike, under 'saturated' in the JSON",
    )
    p.add_argument(
        "--realtime",
        type=int,
        nargs="?",
        const=10,
        default=None,
        metavar="PRIO",
        help="pace the lockstep at the control rate (30 Hz: every solver's period, then "
        "sleep) under SCHED_FIFO at PRIO (default 10), as a companion computer runs "
        "its loop; shields the timing from other processes on a shared machine",
    )
    p.add_argument(
        "--sequential",
        action="store_true",
        help="fly each solver's whole flight in turn instead of period by period (in lockstep "
        "IPOPT evicts the caches between two RTI periods; lockstep suits a noisy machine)",
    )
    p.add_argument(
        "--fleet",
        type=int,
        default=None,
        metavar="N",
        help="instead: N sitl-plant + offboard run pairs over UDP at 30 Hz (offboard/commands/bench_fleet.py; "
        "default: no fleet, the in-process bench)",
    )
    p.add_argument(
        "--fleet-duration",
        type=float,
        default=30.0,
        metavar="S",
        help="--fleet: scenario seconds each pair flies (%(default)s)",
    )
    p.add_argument(
        "--fleet-solver",
        choices=SOLVERS,
        default=None,
        help="--fleet: solver of every offboard run (default: the config's)",
    )
    p.add_argument(
        "--fleet-quiet-streams",
        action="store_true",
        help="--fleet: every offboard run with --quiet-streams (the plant stops the streams it does not read)",
    )
    p.add_argument(
        "--fleet-gcs",
        action="store_true",
        help="--fleet: every sitl-plant with its GCS link (default --no-gcs: no ground station listens)",
    )
    p.add_argument(
        "--fleet-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="--fleet: logs and reports here (default: a new temporary directory)",
    )
    p.set_defaults(func=main)


def machine_info() -> dict:
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import casadi

    return {
        "cpu_model": model,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "load_avg_1m_at_start": round(os.getloadavg()[0], 2),
    }


def _with_solver(config: OffboardConfig, name: str) -> OffboardConfig:
    return replace(config, controller=replace(config.controller, solver=name))


def run_bench(
    config: OffboardConfig,
    scenario,
    solvers: list[str],
    controller: str,
    steps: int | None = None,
    paced: bool = False,
    sequential: bool = False,
    probe: bool = True,
) -> dict:
    kind = ControllerKind(controller)
    duration = None if steps is None else steps * config.controller.dt
    loops, build = {}, {}
    for name in solvers:
        started = time.perf_counter()
        loops[name] = ClosedLoop(kind, _with_solver(config, name), scenario, RunSettings(duration))
        info = dict(getattr(loops[name].stack.nmpc.solver, "build_info", {}))
        info["startup_s"] = round(time.perf_counter() - started, 3)
        build[name] = info
    started = time.perf_counter()
    period = config.controller.dt
    # lockstep: every solver's period k, then k+1; sequential: one whole flight after another
    groups = [list(loops.values())] if not sequential else [[loop] for loop in loops.values()]
    for group in groups:
        t0, k = time.perf_counter(), 0
        while not all(loop.done for loop in group):
            for loop in group:
                if not loop.done:
                    loop.step()
            k += 1
            if paced:  # sleep to the next period boundary, as the real loop does
                delay = t0 + k * period - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
    wall_s = time.perf_counter() - started
    rows = {name: _row(loop, config, build[name]) for name, loop in loops.items()}
    base = rows[BASELINE]
    for row in rows.values():
        row["pos_rmse_ratio"] = row["pos_rmse_m"] / base["pos_rmse_m"]
        for what in ("solve_ms", "step_ms"):
            row[f"speedup_{what}"] = {q: base[what][q] / row[what][q] for q in ("median", "p99")}
    return {
        "controller": controller,
        "scenario": scenario.name,
        "steps": loops[BASELINE].steps,
        "baseline": BASELINE,
        "wall_s": round(wall_s, 2),
        "machine": machine_info(),
        "cost": config.controller.cost,
        "paced_realtime": paced,
        "order": "sequential" if sequential else "lockstep",
        "solvers": rows,
        "forced_failure": ({name: probe_fallback(config, scenario, name) for name in solvers} if probe else {}),
    }


def _row(loop: ClosedLoop, config: OffboardConfig, build: dict) -> dict:
    trace = loop.trace
    summary = summarize(trace, config.controller.mu_max)
    fallbacks = [str(f) for f in trace.rows["fallback"]]
    return {
        "solve_ms": percentiles(trace.array("solve_ms")),
        "step_ms": percentiles(trace.array("step_ms")),
        "iterations_median": float(np.median(trace.array("iterations"))),
        "iterations_max": int(np.max(trace.array("iterations"))),
        "failures": summary["solver_failures"],
        "fallbacks": {f.value: fallbacks.count(f.value) for f in Fallback if f is not Fallback.NONE},
        "pos_rmse_m": summary["pos_rmse_m"],
        "pos_rmse_after_10s_m": summary["pos_rmse_after_10s_m"],
        "qp": dict(getattr(loop.stack.nmpc.solver, "qp_stats", {})),
        "parts_ms": step_parts(loop.parts),
        "build": build,
    }


PARTS = ("prepare", "estimators", "reference", "nmpc", "qp_assembly", "qp_solve", "limits")


def step_parts(parts: list[dict]) -> dict:
    """Percentiles of each part of the control step over a flight (ms): observer, predictor and
    adaptive law; reference over the horizon and feed-forward (both in "prepare" when they run as
    one compiled call, controllers/step_function.py); the NMPC call, and within it the
    QP data (linearisation) and the QP solves (RTI only); the command limits."""
    keys = [k for k in PARTS if any(k in p for p in parts)]
    return {k: percentiles([p.get(k, np.nan) for p in parts]) for k in keys}


def format_parts(results: dict) -> str:
    lines = []
    for name, r in results["solvers"].items():
        cells = ", ".join(f"{k} {v['median']:.3f}/{v['p99']:.3f}" for k, v in r.get("parts_ms", {}).items())
        lines.append(f"{name}: step parts med/p99 ms: {cells}")
    return "\n".join(lines)


def probe_fallback(config: OffboardConfig, scenario, solver: str) -> dict:
    """Force failures and report what the stack did (it must not raise).

    A NaN state twice in a row (expect SHIFTED then HOLD), then a problem infeasible with
    its velocity bounds: a body velocity 3x nu_max that no bounded command can bring back in
    one period (expect NONE twice: the plan keeps the input bounds only, status "state
    bounds relaxed").
    """
    cfg = _with_solver(config, solver)
    stack = ControlStack(ControllerKind.NOMINAL, cfg.vehicle, cfg.controller, scenario.reference)
    eta0, nu0 = np.asarray(scenario.eta0, float), np.asarray(scenario.nu0, float)
    dt = cfg.controller.dt
    seq = [stack.step(0.0, eta0, nu0)]
    nan_eta = eta0.copy()
    nan_eta[0] = np.nan
    seq += [stack.step(dt, nan_eta, nu0), stack.step(2 * dt, nan_eta, nu0)]
    stack.reset()
    seq.append(stack.step(0.0, eta0, nu0))
    fast = np.asarray(cfg.controller.nu_max, float) * 3.0
    seq += [stack.step(dt, eta0, fast), stack.step(2 * dt, eta0, fast)]
    return {
        "nan_state": [s.fallback.value for s in seq[1:3]],
        "infeasible": [s.fallback.value for s in seq[4:6]],
        "infeasible_status": seq[4].status,
        "commands_finite": bool(all(np.all(np.isfinite(s.mu)) for s in seq)),
    }


def format_table(results: dict) -> str:
    head = (
        f"{'solver':<9} {'solve ms med/p95/p99/max':>27} {'step ms med/p95/p99/max':>27} "
        f"{'iter':>5} {'fail':>4} {'rmse m':>7} {'ratio':>6} {'x med':>6} {'x p99':>6}"
    )
    lines = [head, "-" * len(head)]
    for name, r in results["solvers"].items():

        def q(d):
            return f"{d['median']:.3f}/{d['p95']:.3f}/{d['p99']:.3f}/{d['max']:.2f}"

        lines.append(
            f"{name:<9} {q(r['solve_ms']):>27} {q(r['step_ms']):>27} {r['iterations_median']:>5.0f} "
            f"{r['failures']:>4d} {r['pos_rmse_m']:>7.4f} {r['pos_rmse_ratio']:>6.4f} "
            f"{r['speedup_step_ms']['median']:>6.1f} {r['speedup_step_ms']['p99']:>6.1f}"
        )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    if args.fleet is not None:
        from offboard.commands.bench_fleet import run_fleet_command

        return run_fleet_command(args)
    if args.steps is not None and args.steps < 1:
        raise SpecError("--steps must be >= 1")
    config = load_config(args.config)
    scenario = load_scenario(args.scenario)
    solvers = parse_solvers(args.solvers)
    if args.realtime is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
        except (AttributeError, PermissionError, OSError) as exc:
            raise SpecError(f"--realtime: cannot use SCHED_FIFO here ({exc})") from exc
    print(
        f"bench: {args.controller} on {scenario.name}, solvers {', '.join(solvers)} "
        f"({'sequential' if args.sequential else 'lockstep'})",
        flush=True,
    )
    results = run_bench(
        config,
        scenario,
        solvers,
        args.controller,
        args.steps,
        paced=args.realtime is not None,
        sequential=args.sequential,
    )
    results["sched"] = f"SCHED_FIFO {args.realtime}" if args.realtime is not None else "SCHED_OTHER"
    m = results["machine"]
    print(
        f"{results['steps']} steps each, {m['cpus']} CPUs ({m['cpu_model']}), {results['sched']}, "
        f"load {m['load_avg_1m_at_start']}, wall {results['wall_s']} s\n"
    )
    print(format_table(results))
    print(format_parts(results))
    if args.saturated is not None:
        sat = load_scenario(args.saturated)
        print(f"\nsaturated: {args.controller} on {sat.name}", flush=True)
        results["saturated"] = run_bench(
            config,
            sat,
            solvers,
            args.controller,
            args.steps,
            paced=args.realtime is not None,
            sequential=args.sequential,
            probe=False,
        )
        print(
            f"load {results['saturated']['machine']['load_avg_1m_at_start']}, wall {results['saturated']['wall_s']} s\n"
        )
        print(format_table(results["saturated"]))
        print(format_parts(results["saturated"]))
    print("\nx med / x p99: IPOPT's whole-step time over this solver's (median, p99); ratio: pos_rmse over IPOPT's")
    for name, r in results["solvers"].items():
        b = r["build"]
        if b.get("jit"):
            print(
                f"{name}: build {b.get('startup_s')} s (compile {b.get('compile_s')} s, "
                f"{'cached' if b.get('cached') else 'compiled now'}: {b.get('library')})"
            )
    for name, f in results["forced_failure"].items():
        print(
            f"forced failure {name}: NaN state -> {'/'.join(f['nan_state'])}, "
            f"infeasible -> {'/'.join(f['infeasible'])} ({f['infeasible_status']})"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"\njson: {args.json}")
    return 0
