"""The control step's own CPU work: a flight's measurements replayed through its stack, several times.

    python benchmarks/step_replay.py                                   # adaptive_mod, paper, rti-jit
    python benchmarks/step_replay.py --scenario config/scenarios/saturation-paper-x1.5.toml
    python benchmarks/step_replay.py --controller nominal --repeats 5 --realtime
    python benchmarks/step_replay.py --realtime --pace sleep      # one period every 1/30 s, as in flight

One closed-loop flight records what the stack was given each period (t, eta, nu); the stack is
then reset and fed the same sequence --repeats times. Being deterministic it does the same work
every time, so for each period the fastest of the repeats is what the step costs with no other
process in the way (a load spike or the hypervisor taking the core slows one repeat, rarely
all). Printed: that per-period minimum (median, p90, p99, max) beside the plain figures of every
repeat. `offboard bench` shows the same step under the load of the moment, in lockstep with IPOPT.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flightspec import load_scenario
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.controllers import ALL_CONTROLLERS, ControllerKind
from offboard.experiment.runner import ClosedLoop, RunSettings


def _wait_for(due: float, pace: str, clock) -> None:
    """Until the period's start: `sleep` as the flight loop does; `spin` sleeps to 1 ms before it and
    busy-waits the rest (the CPU cannot drop into an idle state just before the step); `busy`
    busy-waits the whole period (the core is never given up, so nothing else runs on it)."""
    early = {"spin": 1e-3, "busy": float("inf")}.get(pace, 0.0)
    delay = due - early - clock()
    if delay > 0:
        time.sleep(delay)
    while pace in ("spin", "busy") and clock() < due:
        pass


def record_and_replay(
    kind: str,
    config_path: Path,
    scenario_path: Path,
    solver: str,
    seconds: float | None,
    repeats: int,
    pace: str = "none",
    rate_hz: float = 30.0,
) -> tuple[np.ndarray, dict]:
    cfg = load_config(config_path)
    cfg = replace(cfg, controller=replace(cfg.controller, solver=solver))
    loop = ClosedLoop(ControllerKind(kind), cfg, load_scenario(scenario_path), RunSettings(seconds))
    stack, given = loop.stack, []
    step = stack.step

    def recording(t, eta, nu, *rest):
        given.append((t, np.array(eta, float), np.array(nu, float), *rest))
        return step(t, eta, nu, *rest)

    stack.step = recording
    while not loop.done:
        loop.step()
    stack.step = step
    times = np.empty((repeats, len(given)))
    clock = time.perf_counter
    solver = stack.nmpc.solver
    for r in range(repeats):
        before = dict(getattr(solver, "qp_stats", {}))
        stack.reset()
        t0 = clock()
        for k, args in enumerate(given):
            if pace != "none":
                _wait_for(t0 + k / rate_hz, pace, clock)
            start = clock()
            stack.step(*args)
            times[r, k] = (clock() - start) * 1e3
    after = getattr(solver, "qp_stats", {})
    return times, {k: after[k] - before.get(k, 0) for k in after}  # one replay's QPs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="adaptive_mod", choices=ALL_CONTROLLERS)
    ap.add_argument("--scenario", type=Path, default=DEFAULT_CONFIG.parent / "scenarios" / "paper.toml")
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    ap.add_argument("--solver", default="rti-jit")
    ap.add_argument("--seconds", type=float, default=None, help="scenario seconds (default: all of it)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--realtime",
        type=int,
        nargs="?",
        const=10,
        default=None,
        metavar="PRIO",
        help="SCHED_FIFO at PRIO (default 10) while replaying",
    )
    ap.add_argument(
        "--pace",
        choices=("none", "sleep", "spin", "busy"),
        default="none",
        help="none: the periods back to back (warm caches); sleep: one every 1/30 s, idle between, as "
        "in flight; spin: the same, busy-waiting the last 1 ms before each; busy: busy-waiting "
        "all of the time between (a core of CPU)",
    )
    args = ap.parse_args(argv)
    if args.realtime is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
    load = os.getloadavg()[0]
    times, qp = record_and_replay(
        args.controller, args.config, args.scenario, args.solver, args.seconds, args.repeats, args.pace
    )

    def row(name, ms):
        q = np.percentile(ms, [50, 90, 99])
        return f"{name:<24} {q[0]:7.3f} {q[1]:7.3f} {q[2]:7.3f} {np.max(ms):8.3f}"

    sched = f"SCHED_FIFO {args.realtime}" if args.realtime is not None else "SCHED_OTHER"
    print(
        f"step replay: {args.controller} on {args.scenario.stem}, {args.solver}, {times.shape[1]} periods x "
        f"{args.repeats}, pace {args.pace}, {sched}, 1-min load {load:.2f}"
    )
    print(f"{'ms':<24} {'median':>7} {'p90':>7} {'p99':>7} {'max':>8}")
    print(row("fastest of the repeats", times.min(axis=0)))
    for r in range(args.repeats):
        print(row(f"repeat {r + 1}", times[r]))
    if qp:
        print(f"QPs of one replay: {qp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
