"""`offboard record --out FILE`: write every telemetry message heard to an MCAP file.

Channels are the zenoh keys (JSON messages with JSON Schemas) and, beside them, the same
data as ROS 2 well-known messages (nav_msgs/Odometry, tf2_msgs/TFMessage, nav_msgs/Path,
geometry_msgs/TwistStamped, ...; schema encoding ros2msg, CDR), so Foxglove's 3D panel shows
the vehicle and its paths without configuration. SIGINT/SIGTERM (or --duration / --count,
which counts telemetry messages) finish the file cleanly."""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import time
from pathlib import Path

from offboard.telemetry import schema
from offboard.telemetry.listener import TelemetryListener
from offboard.telemetry.recording import McapRecorder
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, add_zenoh_args, describe, open_session


def register(sub) -> None:
    p = sub.add_parser("record", help="record telemetry to MCAP (Foxglove)", description=__doc__)
    p.add_argument("--out", type=Path, required=True, help="MCAP file to write (refused if it exists, unless --force)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--vehicle", default="all", help="vehicle id to record, or 'all' (default)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--count", type=int, default=None, help="stop after N messages (default: no limit)")
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument("--truth-prefix", default=schema.TRUTH_PREFIX, help="plant key prefix (%(default)s)")
    p.add_argument("--json-only", action="store_true", help="skip the ROS 2 well-known channels")
    add_zenoh_args(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.out.exists() and not args.force:
        print(
            f"offboard record: --out {args.out}: exists; pick another name or add --force to replace it",
            file=sys.stderr,
        )
        return 2
    stop = {"flag": False}

    def on_signal(signum, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    opts = ZenohOptions.from_args(args)
    try:
        session = open_session(opts)
    except ZenohSetupError as exc:
        print(f"offboard record: {exc}", file=sys.stderr)
        return 2
    listener = TelemetryListener(session, args.prefix, args.truth_prefix, args.vehicle).start()
    deadline = None if args.duration is None else time.monotonic() + args.duration
    print(f"recording to {args.out} ({describe(opts)}); Ctrl-C to stop", file=sys.stderr, flush=True)
    with McapRecorder(args.out, args.prefix, ros2=not args.json_only) as rec:
        try:
            while not stop["flag"]:
                if deadline is not None and time.monotonic() > deadline:
                    break
                if args.count is not None and rec.messages >= args.count:
                    break
                try:
                    rec.write(listener.events.get(timeout=0.1))
                except queue.Empty:
                    pass
        finally:
            listener.stop()
            while True:  # what already arrived still goes in
                try:
                    rec.write(listener.events.get_nowait())
                except queue.Empty:
                    break
            session.close()
    extra = f" (+ {rec.ros2_messages} as ROS 2 messages)" if rec.ros2 else ""
    print(f"wrote {rec.messages} messages{extra} to {args.out}", file=sys.stderr)
    return 0
