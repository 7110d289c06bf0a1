"""`offboard watch`: a live view of every vehicle on the Zenoh network.

One row per vehicle. The default view fits 80 terminal columns: vehicle (red when its
liveliness is gone), step rate, scenario time, position error, solver time and status.
`--wide` adds the controller, yaw error, disturbance estimates against the plant's truth
(when a sitl-plant publishes it), link state and publisher drops; `--columns` picks any
set. A vehicle flying `offboard run --live` gets a line under the table with its live state
(holding / moving / arrived / landing, seq, distance to the goal, refusals); `--columns ...,live`
shows it as a column instead. `--json` prints one JSON line per control step instead (all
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

from flightspec import SpecError
from offboard.live.inbox import STATE as LIVE_STATE
from offboard.telemetry import schema
from offboard.telemetry.listener import StepAssembler, TelemetryListener, tracking_errors
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, add_zenoh_args, describe, open_session


def register(sub) -> None:
    p = sub.add_parser("watch", help="live view of vehicles' telemetry over Zenoh", description=__doc__)
    p.add_argument("--vehicle", default="all", help="vehicle id to show, or 'all' (default)")
    p.add_argument("--json", action="store_true", help="one JSON line per control step on stdout")
    p.add_argument("--count", type=int, default=None, help="exit after N steps (all vehicles together; default: never)")
    p.add_argument("--timeout", type=float, default=None, help="give up after S seconds (exit 1; default: never)")
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument("--truth-prefix", default=schema.TRUTH_PREFIX, help="plant key prefix (%(default)s)")
    view = p.add_mutually_exclusive_group()
    view.add_argument(
        "--wide", action="store_true", help="every column: estimates vs truth, link, drops (about 200 terminal columns)"
    )
    view.add_argument(
        "--columns",
        default=None,
        metavar="LIST",
        help=f"comma list of columns to show, from {', '.join(COLUMNS)} "
        f"(default: {','.join(COMPACT)}, which fits 80 columns)",
    )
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
    live: dict | None = None  # the last live/state (offboard run --live)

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


def _fmt_vec(v, n=4, fmt="{:+.2f}", per_line=4) -> str:
    if not v:
        return "-"
    cells = ["nan" if x is None else fmt.format(x) for x in v[:n]]
    return "\n".join(" ".join(cells[i : i + per_line]) for i in range(0, len(cells), per_line))


def _vec2(v) -> str:
    """A 4-vector on two lines (x y / z yaw), so three of them fit a 200-column terminal."""
    return _fmt_vec(v, per_line=2)


def _dist(a, b) -> float | None:
    if not a or len(a) != len(b) or any(x is None for x in a):
        return None
    return math.dist(a, b)


@dataclass(frozen=True)
class Column:
    """One column of the live table: header, how to fill it from (view, record, now), and
    whether its text may wrap onto a second line instead of being cut (long vectors)."""

    header: str
    cell: object
    wrap: bool = False
    justify: str = "right"


def _alive(v: VehicleView, r, now) -> str:
    return ("[green]yes[/]" if v.alive else "[red]no[/]") + (" +truth" if v.truth_alive else "")


def _vehicle(v: VehicleView, r, now) -> str:
    from rich.markup import escape

    name = escape(v.vehicle_id) + (" +truth" if v.truth_alive else "")
    return f"[green]{name}[/]" if v.alive else f"[red]{name} (gone)[/]"


def _solve(v: VehicleView, r, now) -> str:
    solve = sorted(v.solve_ms)
    return f"{solve[len(solve) // 2]:.1f}/{solve[-1]:.1f}" if solve else "-"


def _truth(r) -> dict:
    return r.get("truth") or {}


def _pos_vs_truth(v, r, now) -> str:
    truth_eta = _truth(r).get("state", {}).get("eta")
    if truth_eta and all(x is not None for x in truth_eta[:3]):
        return f"{math.dist(truth_eta[:3], [x or 0.0 for x in r['state']['eta'][:3]]):.3f}"
    return "-"


def _d_err(v, r, now) -> str:
    d_true = _truth(r).get("disturbance", {}).get("d")
    if not (d_true and all(x is not None for x in d_true)):
        return "-"
    errs = [_dist(r[k]["d_hat"], d_true) for k in ("estimate/observer", "estimate/adaptive")]
    return "\n".join("-" if e is None else f"{e:.3f}" for e in errs)


def _status(v, r, now) -> str:
    st = r["status"]
    fallback = st.get("fallback", "")
    return f"{st.get('status', '')}" + (f" {fallback}" if fallback and fallback != "none" else "")


def _drops(v, r, now) -> str:
    pub = r["status"].get("publisher", {})
    return str(pub.get("dropped_queue_full", 0) + pub.get("publish_failed", 0))


def live_text(live: dict | None) -> str:
    """'moving seq 12 2.31 m' from a live/state payload; '-' without one."""
    if not live:
        return "-"
    parts = [str(live.get("state", "?"))]
    if live.get("seq") is not None:
        parts.append(f"seq {live['seq']}")
    dist = live.get("distance_m")
    if isinstance(dist, (int, float)):
        parts.append(f"{dist:.2f} m")
    refused = sum(sum(v.values()) for v in (live.get("refused") or {}).values() if isinstance(v, dict))
    if refused:
        parts.append(f"{refused} refused")
    return " ".join(parts)


COLUMNS = {
    "vehicle": Column("vehicle", _vehicle, justify="left"),
    "alive": Column("alive", _alive, justify="left"),
    "ctrl": Column("ctrl", lambda v, r, now: r["status"].get("controller", "?"), justify="left"),
    "rate": Column("Hz", lambda v, r, now: f"{v.rate_hz(now):.1f}"),
    "t": Column("t [s]", lambda v, r, now: f"{r['t_s'] or 0:.1f}"),
    "e_pos": Column("|e_p| m", lambda v, r, now: f"{tracking_errors(r)[0]:.3f}"),
    "e_psi": Column("e_psi\nrad", lambda v, r, now: f"{tracking_errors(r)[1]:+.3f}"),
    "solve": Column("solve ms\np50/max", _solve),
    "status": Column("status\n(fallback)", _status, wrap=True, justify="left"),
    "d_obs": Column("d_hat\nobserver", lambda v, r, now: _vec2(r["estimate/observer"]["d_hat"])),
    "d_adapt": Column("d_hat\nadaptive", lambda v, r, now: _vec2(r["estimate/adaptive"]["d_hat"])),
    "d_true": Column("d true", lambda v, r, now: _vec2(_truth(r).get("disturbance", {}).get("d"))),
    "d_err": Column("|d_hat-d|\nobs/adapt", _d_err),
    "pos_truth": Column("pos err vs\ntruth m", _pos_vs_truth),
    "link": Column("link", lambda v, r, now: r["status"].get("link", "") or "-", wrap=True, justify="left"),
    "drops": Column("drops", _drops),
    "live": Column("live", lambda v, r, now: live_text(v.live), wrap=True, justify="left"),
}
COMPACT = ("vehicle", "rate", "t", "e_pos", "solve", "status")  # fits 80 columns
WIDE = (
    "vehicle",
    "ctrl",
    "rate",
    "t",
    "e_pos",
    "e_psi",
    "solve",
    "status",
    "d_obs",
    "d_adapt",
    "d_true",
    "d_err",
    "pos_truth",
    "link",
    "drops",
)


def parse_columns(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in COLUMNS]
    if bad or not names:
        raise SpecError(f"--columns: unknown column {bad[0] if bad else text!r}; choose from {', '.join(COLUMNS)}")
    return names


def build_table(views: dict[str, VehicleView], now: float, link_text: str, columns: tuple[str, ...] = COMPACT):
    from rich.table import Table
    from rich.text import Text

    t = Table(title=f"offboard watch — {link_text}", expand=False, title_justify="left")
    for name in columns:
        col = COLUMNS[name]
        t.add_column(
            Text(col.header),
            no_wrap=not col.wrap,
            overflow="fold",
            justify=col.justify,
            min_width=max(len(w) for w in col.header.split()),
        )
    for vid in sorted(views):
        v = views[vid]
        r = v.last
        if r is None:
            t.add_row(*[COLUMNS[c].cell(v, r, now) if c in ("vehicle", "alive", "live") else "-" for c in columns])
            continue
        t.add_row(*[COLUMNS[c].cell(v, r, now) for c in columns])
    if not views:
        t.caption = "waiting for a vehicle's telemetry ..."
    elif "live" not in columns and any(v.live for v in views.values()):
        t.caption = "\n".join(f"live {vid}: {live_text(v.live)}" for vid, v in sorted(views.items()) if v.live)
        t.caption_justify = "left"
    return t


def main(args: argparse.Namespace) -> int:
    columns = WIDE if args.wide else parse_columns(args.columns) if args.columns else COMPACT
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

        live = Live(build_table(views, time.time(), describe(opts), columns), refresh_per_second=4)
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
                if ev.kind == "data" and ev.prefix == args.prefix and ev.topic == LIVE_STATE:
                    view.live = ev.payload
                record = assembler.feed(ev)
                if record is not None:
                    record["live"] = view.live
                    view.add(record)
                    seen += 1
                    if args.json:
                        sys.stdout.write(json.dumps(record, separators=(",", ":")) + "\n")
                        sys.stdout.flush()
            if live is not None and time.monotonic() - last_draw > 0.25:
                last_draw = time.monotonic()
                live.update(build_table(views, time.time(), describe(opts), columns))
    except KeyboardInterrupt:
        pass
    finally:
        if live is not None:
            live.update(build_table(views, time.time(), describe(opts), columns))
            live.stop()
        listener.stop()
        session.close()
    return code
