"""The four controllers on the 6-DoF plant, calm air and wind, with the vehicle file identified on it.

The paper's reference (config/scenarios/paper.toml) without its additive disturbance (the
disturbance here is physical wind: mean 3,1,0 m/s + Dryden 0.8 m/s). Prints a Markdown table
(rmse after 10 s, at-bound % per axis, limit cycle) and writes <out>/table.json.

    python benchmarks/rigid_body_table.py --out results/rigid_body_table            # lockstep (default)
    python benchmarks/rigid_body_table.py --udp --speedup 0.5 --controllers nominal adaptive_mod

Default, lockstep: the controller stack (offboard.controllers) and the 6-DoF plant
(sitl_plant.rigid_body) in one process, one control period (1/30 s) of plant steps per
controller step, starting in hover at the scenario's start; deterministic and independent of
the machine's load (this script may import both packages; they never import each other).
--udp: `offboard run` against `sitl-plant --physics rigid-body`, two processes over loopback
UDP, take-off included; --speedup below 1 gives both more wall time per simulated second on a
busy machine. The plant's offboard-loss timeout and the companion's staleness limit are widened
(3 s, 1 s) so that a scheduling hiccup of the machine does not end a flight: the failsafes are
not what is measured here.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from offboard.ports import free_instances, free_port

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "config" / "scenarios" / "paper.toml"
VEHICLE = REPO / "config" / "vehicles" / "rigid-body.toml"
CONTROLLERS = ("nominal", "adaptive", "mod", "adaptive_mod")
CONDITIONS = {"calm": (), "wind": ("--wind-mean", "3,1,0", "--wind-turbulence", "0.8", "--wind-seed", "1")}
WIND = {"calm": ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), "wind": ((3.0, 1.0, 0.0), (0.8, 0.8, 0.8))}


def lockstep_flight(controller: str, condition: str, duration_s: float, config, probe=None):
    """Controller and plant in one process, in lockstep (no link, no clock): the Trace, or a
    string saying why the flight stopped. config: an OffboardConfig (load_config of a vehicle
    file, possibly with its controller settings replaced). probe(t, stack, out, plant), if
    given, is called after every control step with the plant before its substeps (diagnostics)."""
    from flightspec import load_scenario
    from offboard.controllers import ControllerKind, ControlStack
    from offboard.experiment.trace import Trace
    from sitl_plant.rigid_body import RigidBodyPlant
    from sitl_plant.rigid_body_wind import WindSpec

    scenario = load_scenario(PAPER)
    ctrl = config.controller
    mean, sigma = WIND[condition]
    plant = RigidBodyPlant(tuple(scenario.eta0), h=1.0 / 200.0, wind=WindSpec(mean, sigma, 5.0, seed=1))
    plant.start_hovering()
    stack = ControlStack(ControllerKind(controller), config.vehicle, ctrl, scenario.reference)
    trace = Trace(controller, ctrl.dt)
    substeps = round(ctrl.dt / plant.h)
    zero = (0.0, 0.0, 0.0, 0.0)
    for k in range(round(duration_s / ctrl.dt)):
        t = k * ctrl.dt
        eta, nu = np.array(plant.eta), np.array(plant.nu)
        start = time.perf_counter()
        out = stack.step(t, eta, nu)
        trace.append(t, eta, nu, out, zero, (time.perf_counter() - start) * 1e3)
        if probe is not None:
            probe(t, stack, out, plant)
        mu = tuple(float(v) for v in out.mu)
        for _ in range(substeps):
            plant.step(mu, None)
        if not plant.is_finite():
            return f"plant not finite at {t:.2f} s"
    return trace


def fly_lockstep(controller: str, condition: str, args: argparse.Namespace) -> dict:
    from offboard.config import load_config
    from offboard.experiment.metrics import summarize

    config = load_config(args.config)
    trace = lockstep_flight(controller, condition, args.duration, config)
    if isinstance(trace, str):
        return {"controller": controller, "condition": condition, "stop_reason": trace}
    r = summarize(trace, config.controller.mu_max)
    return {
        "controller": controller,
        "condition": condition,
        "stop_reason": "completed",
        "steps": r["steps"],
        "rmse_after_10s_m": r["pos_rmse_after_10s_m"],
        "at_bound_pct": [100 * v for v in r["chatter"]["at_bound_fraction"]],
        "limit_cycle_hz": r["chatter"]["limit_cycle_hz"],
        "solver_failures": r["solver_failures"],
    }


def fly(controller: str, condition: str, args: argparse.Namespace, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    inst = free_instances(1, start=600 + os.getpid() % 300, stop=999)[0]
    speed = str(args.speedup)
    logs, procs = [], []

    def start(name: str, *argv: str) -> subprocess.Popen:
        fh = (out / f"{name}.log").open("wb")
        logs.append(fh)
        proc = subprocess.Popen([sys.executable, "-m", *argv], cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT)
        procs.append(proc)
        return proc

    try:
        start(
            "plant",
            "sitl_plant.cli",
            "--physics",
            "rigid-body",
            "--instance",
            str(inst),
            "--bind",
            "127.0.0.1",
            "--speedup",
            speed,
            "--gcs-target",
            f"127.0.0.1:{free_port()}",
            "--no-disturbance",
            "--offboard-timeout",
            "3",
            *CONDITIONS[condition],
        )
        time.sleep(1.0)
        run = start(
            "run",
            "offboard.cli",
            "run",
            "--arm",
            "--instance",
            str(inst),
            "--speedup",
            speed,
            "--controller",
            controller,
            "--scenario",
            str(PAPER),
            "--config",
            str(args.config),
            "--duration",
            str(args.duration),
            "--connect-timeout",
            "60",
            "--report",
            str(out / "report"),
            "--no-figures",
            "--telemetry",
            "off",
            "--stale-after",
            "1.0",
            "--heartbeat-timeout",
            "6",
        )
        rc = run.wait(timeout=(args.duration + 60) / args.speedup + 120)
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        for fh in logs:
            fh.close()
    row = {"controller": controller, "condition": condition, "run_exit": rc}
    results = out / "report" / "results.json"
    if not results.exists():
        return {**row, "stop_reason": "no report"}
    r = json.loads(results.read_text())[controller]
    chatter = r.get("chatter", {})
    at_bound = chatter.get("at_bound_fraction", [float("nan")] * 4)
    cycles = chatter.get("limit_cycle_hz", [None] * 4)
    return {
        **row,
        "stop_reason": r.get("stop_reason"),
        "steps": r.get("steps"),
        "rmse_after_10s_m": r.get("pos_rmse_after_10s_m"),
        "at_bound_pct": [100 * v for v in at_bound],
        "limit_cycle_hz": cycles,
        "deadline_misses": r.get("deadline_misses"),
    }


def _fmt(row: dict) -> str:
    if row.get("rmse_after_10s_m") is None:
        return f"| {row['condition']} | {row['controller']} | - | - | - | {row.get('stop_reason')} |"
    bound = " / ".join(f"{v:.0f}" for v in row["at_bound_pct"])
    cycles = [f"{'xyzψ'[i]} {f:.2f} Hz" for i, f in enumerate(row["limit_cycle_hz"]) if f is not None]
    return (
        f"| {row['condition']} | {row['controller']} | {row['rmse_after_10s_m']:.3f} | {bound} | "
        f"{', '.join(cycles) or 'none'} | {row['stop_reason']} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "results" / "rigid_body_table")
    ap.add_argument("--config", type=Path, default=VEHICLE, help="vehicle file the controllers use (%(default)s)")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--conditions", nargs="+", choices=tuple(CONDITIONS), default=list(CONDITIONS))
    ap.add_argument("--duration", type=float, default=40.0, help="scenario seconds per flight (%(default)s)")
    ap.add_argument("--udp", action="store_true", help="two processes over UDP instead of lockstep")
    ap.add_argument("--speedup", type=float, default=1.0, help="--udp: both processes (%(default)s)")
    args = ap.parse_args(argv)
    if not (args.speedup > 0 and args.duration > 10):
        ap.error("--speedup must be > 0 and --duration > 10 s (the rmse is taken after 10 s)")
    rows = []
    print(f"load {open('/proc/loadavg').read().split()[0]}; wind: {' '.join(CONDITIONS['wind'])}", flush=True)
    print("| air | controller | rmse after 10 s (m) | at bound % (x / y / z / yaw) | limit cycle | stop |")
    print("|---|---|---|---|---|---|", flush=True)
    for condition in args.conditions:
        for controller in args.controllers:
            row = (
                fly(controller, condition, args, args.out / f"{condition}-{controller}")
                if args.udp
                else fly_lockstep(controller, condition, args)
            )
            rows.append(row)
            print(_fmt(row), flush=True)
    print(f"load {open('/proc/loadavg').read().split()[0]}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.json").write_text(
        json.dumps(
            {
                "mode": "udp" if args.udp else "lockstep",
                "speedup": args.speedup,
                "duration_s": args.duration,
                "config": str(args.config),
                "wind": CONDITIONS["wind"],
                "rows": rows,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
