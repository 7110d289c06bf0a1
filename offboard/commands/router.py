"""`offboard router`: a Zenoh router in this process (a session in mode "router"; no zenohd).

Run it on the ground station; controllers and watchers on other machines connect to it
with `--zenoh-connect tcp/<ground-station>:7447`. `--connect` joins other routers."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from offboard.telemetry.session import ZenohOptions, ZenohSetupError, open_session


def register(sub) -> None:
    p = sub.add_parser("router", help="run a Zenoh router in-process", description=__doc__)
    p.add_argument(
        "--listen", action="append", metavar="EP", help="endpoint to listen on (repeatable; default tcp/0.0.0.0:7447)"
    )
    p.add_argument("--connect", action="append", metavar="EP", help="other router to join (repeatable; default: none)")
    p.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 config file (the flags override it; default: none)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    opts = ZenohOptions(
        mode="router",
        listen=tuple(args.listen or ["tcp/0.0.0.0:7447"]),
        connect=tuple(args.connect or ()),
        config_file=args.zenoh_config,
    )
    try:
        session = open_session(opts)
    except ZenohSetupError as exc:
        print(f"offboard router: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    print(
        f"router {session.zid()} listening on {', '.join(opts.listen)}"
        + (f", connected to {', '.join(opts.connect)}" if opts.connect else ""),
        flush=True,
    )
    while not done.wait(5.0):
        pass
    session.close()
    print("router stopped", flush=True)
    return 0
