"""`offboard watch`: a live view of every vehicle on the Zenoh network.

One row per vehicle: liveliness, controller, step rate, tracking error, solver time,
disturbance estimates against the plant's truth (when a sitl-plant publishes it), link
state and publisher drops. `--json` prints one JSON line per control step instead (all
seven topics of the step plus the latest truth); `--count N` exits after N steps.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import queue
import sys
import time
from dataclasses import dataclass, field

from offboard.telemetry import schema
from offboard.telemetry.listener import StepAssembler, TelemetryListener, tracking_errors
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, add_zenoh_args, describe, open_session


def register(sub) -> None:
    p = sub.add_parser("watch", help="live view of vehicles' telemetry over Zenoh", description=__doc__)
    p.add_argument("--vehicle", default="all", help="vehicle id to show, or 'all' (default)")
    p.add_argument("--json", action="store_true", help="one JSON line per control step on stdout")
    p.add_argument("--count", type=int, default=None, help="exit after N steps (all vehicles together)")
    p.add_argument("--timeout", type=float, default=None, help="give up after S seconds (exit 1)")
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument("--truth-prefix", default=schema.TRUTH_PREFIX, help="plant key prefix (%(default)s)")
    add_zenoh_args(p)
    p.set_defaults(func=main)


@dataclass
class VehicleView:
    vehicle_id: str
    alive: bool = False
    truth_alive: bool = False
    last: dict | None = None
    rx_times: collections.deque = field(default_factory=lambda: collections.deque(maxlen=90))
    solve_ms: collections.deque = field(default_factory=lambda: collections.deque(maxlen=90))
    steps: int = 0

    def add(self, record: dict) -> None:
        self.last = record
        self.steps += 1
        self.rx_times.append(record["rx_s"])
        s = record["timing"].get("solve_ms")
        if s is not None:
            self.solve_ms.append(s)

    def rate_hz(self, now: float) -> float:
        recent = [t for t in self.rx_times if now - t <= 2.0]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)


def _fmt_vec(v, n=4, fmt="{:+.2f}") -> str:
    if not v:
        return "-"
    return " ".join("nan" if x is None else fmt.format(x) for x in v[:n])


def _dist(a, b) -> float | None:
    if not a or len(a) != len(b) or any(x is None for x in a):
        return None
    return math.dist(a, b)


def build_table(views: dict[str, VehicleView], now: float, link_text: str):
    from rich.table import Table

    t = Table(title=f"offboard watch — {link_text}", expand=False)
    for col in ("vehicle", "alive", "ctrl", "rate Hz", "t [s]", "|e_p| m", "e_psi rad", "solve ms p50/max",
                "d_hat obs", "d_hat adapt", "d true", "|d_hat-d| obs/adapt", "pos err vs truth m", "status", "link",
                "drops"):
        t.add_column(col, no_wrap=True)
    for vid in sorted(views):
        v = views[vid]
        r = v.last
        alive = ("[green]yes[/]" if v.alive else "[red]no[/]") + (" +truth" if v.truth_alive else "")
        if r is None:
            t.add_row(vid, alive, *["-"] * 14)
            continue
        e_p, e_psi = tracking_errors(r)
        solve = sorted(v.solve_ms)
        solve_txt = f"{solve[len(solve) // 2]:.1f}/{solve[-1]:.1f}" if solve else "-"
        truth = r.get("truth") or {}
        d_true = truth.get("disturbance", {}).get("d")
        truth_eta = truth.get("state", {}).get("eta")
        if truth_eta and all(x is not None for x in truth_eta[:3]):
            eta = r["state"]["eta"]
            pos_err = f"{math.dist(truth_eta[:3], [x or 0.0 for x in eta[:3]]):.3f}"
        else:
            pos_err = "-"
        d_err = "-"
        if d_true and all(x is not None for x in d_true):
            errs = [_dist(r[k]["d_hat"], d_true) for k in ("estimate/observer", "estimate/adaptive")]
            d_err = "/".join("-" if e is None else f"{e:.3f}" for e in errs)
        pub = r["status"].get("publisher", {})
        drops = pub.get("dropped_queue_full", 0) + pub.get("publish_failed", 0)
        t.add_row(vid, alive, r["status"].get("controller", "?"), f"{v.rate_hz(now):.1f}", f"{r['t_s'] or 0:.1f}",
                  f"{e_p:.3f}", f"{e_psi:+.3f}", solve_txt, _fmt_vec(r["estimate/observer"]["d_hat"]),
                  _fmt_vec(r["estimate/adaptive"]["d_hat"]), _fmt_vec(d_true), d_err, pos_err,
                  f"{r['status'].get('status', '')}/{r['status'].get('fallback', '')}",
                  r["status"].get("link", "") or "-", str(drops))
    return t


def main(args: argparse.Namespace) -> int:
    opts = ZenohOptions.from_args(args)
    try:
        session = open_session(opts)
    except ZenohSetupError as exc:
        print(f"offboard watch: {exc}", file=sys.stderr)
        return 2
    listener = TelemetryListener(session, args.prefix, args.truth_prefix, args.vehicle).start()
    assembler = StepAssembler(args.prefix)
    views: dict[str, VehicleView] = {}
    seen = 0
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    live = None
    if not args.json:
        from rich.live import Live
        live = Live(build_table(views, time.time(), describe(opts)), refresh_per_second=4)
        live.start()
    last_draw = 0.0
    code = 0
    try:
        while args.count is None or seen < args.count:
            if deadline is not None and time.monotonic() > deadline:
                print(f"offboard watch: timeout after {args.timeout} s with {seen} steps", file=sys.stderr)
                code = 1
                break
            try:
                ev = listener.events.get(timeout=0.1)
            except queue.Empty:
                ev = None
            if ev is not None:
                view = views.setdefault(ev.vehicle_id, VehicleView(ev.vehicle_id))
                if ev.kind == "alive":
                    if ev.prefix == args.prefix:
                        view.alive = ev.alive
                    else:
                        view.truth_alive = ev.alive
                record = assembler.feed(ev)
                if record is not None:
                    view.add(record)
                    seen += 1
                    if args.json:
                        sys.stdout.write(json.dumps(record, separators=(",", ":")) + "\n")
                        sys.stdout.flush()
            if live is not None and time.monotonic() - last_draw > 0.25:
                last_draw = time.monotonic()
                live.update(build_table(views, time.time(), describe(opts)))
    except KeyboardInterrupt:
        pass
    finally:
        if live is not None:
            live.update(build_table(views, time.time(), describe(opts)))
            live.stop()
        listener.stop()
        session.close()
    return code
