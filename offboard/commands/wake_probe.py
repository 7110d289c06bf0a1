"""A bare 30 Hz timer: what the host alone does to a periodic loop, measured beside a fleet.

`offboard bench --fleet` starts one of these next to its pairs (under --realtime at one SCHED_FIFO
priority above their `offboard run`, so none of them can delay it). It does no work: it sleeps to the next
period's start with the loop's own clock and rule (a wake-up counts as a miss when it comes
after the following period's start, and the grid is then re-anchored, as FlightLoop.run does).
So its miss rate is the floor any 30 Hz loop meets on this machine at that moment (VM steal,
other sessions' kernel work): a pair's misses above it are the fleet's, those at it are the host's.

    python -m offboard.commands.wake_probe --duration 30 [--realtime 10] [--json FILE]

It runs until --duration or SIGINT/SIGTERM and writes every wake-up (monotonic s, whether it
missed, lateness ms), so the bench can count the same window as its pairs.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from offboard.clock import MonotonicClock


def probe(duration_s: float, rate_hz: float = 30.0, clock=None, stop=lambda: False) -> list[tuple[float, bool, float]]:
    """Sleep to a rate_hz grid for duration_s (or until stop()); -> one (clock s, missed, late ms) per wake-up."""
    clock = clock or MonotonicClock()
    period = 1.0 / rate_hz
    wakes: list[tuple[float, bool, float]] = []
    deadline = clock.now()
    end = deadline + duration_s
    while deadline < end and not stop():
        deadline += period
        clock.sleep_until(deadline)
        now = clock.now()
        missed = now > deadline + period  # the loop's rule with no work: the next start is passed
        wakes.append((now, missed, max(0.0, now - deadline) * 1e3))
        if missed:
            deadline = now
    return wakes


def summarize(wakes, t_from: float = float("-inf"), t_to: float = float("inf")) -> dict:
    """Periods, misses and lateness quantiles (ms) of the wake-ups between two instants."""
    inside = [(m, late) for t, m, late in wakes if t_from <= t <= t_to]
    n = len(inside)
    if not n:
        return {"periods": 0, "misses": 0, "miss_pct": None, "late_ms": None}
    late = sorted(x for _, x in inside)
    misses = sum(1 for m, _ in inside if m)

    def q(f: float) -> float:
        return round(late[min(n - 1, int(f * n))], 3)

    return {
        "periods": n,
        "misses": misses,
        "miss_pct": round(100.0 * misses / n, 2),
        "late_ms": {"median": q(0.5), "p99": q(0.99), "max": round(late[-1], 1)},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m offboard.commands.wake_probe", description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=30.0, metavar="S", help="seconds to run (%(default)s)")
    p.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="timer rate (%(default)s)")
    p.add_argument("--realtime", type=int, default=None, metavar="PRIO", help="under SCHED_FIFO at PRIO")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the summary and every wake-up here")
    args = p.parse_args(argv)
    sched = "SCHED_OTHER"
    if args.realtime is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
            sched = f"SCHED_FIFO {args.realtime}"
        except (AttributeError, OSError, ValueError) as exc:
            print(f"wake_probe: --realtime ignored ({exc})", file=sys.stderr)
    stopped = {"now": False}

    def on_signal(*_):
        stopped["now"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    clock = MonotonicClock()
    origin_s = time.monotonic() - clock.now()  # the loop's clock on the system's base (other processes')
    wakes = [
        (t + origin_s, m, late) for t, m, late in probe(args.duration, args.rate, clock, stop=lambda: stopped["now"])
    ]
    summary = dict(summarize(wakes), sched=sched, rate_hz=args.rate)
    if args.json:
        args.json.write_text(json.dumps(dict(summary, wakes=[[round(t, 4), m, round(x, 3)] for t, m, x in wakes])))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
