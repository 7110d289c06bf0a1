"""`offboard impair`: a UDP relay between controller and plant that loses, delays, jitters,
duplicates, reorders and pollutes datagrams on purpose (offboard/link/impair.py), seeded.

    sitl-plant --instance 3                                  # binds 14583
    offboard impair --listen 127.0.0.1:24000 --forward 127.0.0.1:14583 --loss 0.05 --delay 50
    offboard run --connect udpout:127.0.0.1:24000            # the controller speaks first

`--start-paused` relays untouched until SIGUSR1 (each SIGUSR1 toggles), so a test can impair
only the tracking phase. Counts what it did per direction and prints a summary on SIGINT/SIGTERM (or after --duration);
with --stats FILE it also writes the counters as JSON (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from flightspec import SpecError
from offboard.link.impair import Impairment, ImpairRelay, parse_host_port


def register(sub) -> None:
    p = sub.add_parser(
        "impair",
        help="UDP relay that impairs the link (loss, delay, dup, ...)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--listen", required=True, metavar="HOST:PORT", help="where the controller sends")
    p.add_argument("--forward", required=True, metavar="HOST:PORT", help="the plant's link (e.g. 127.0.0.1:14580)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P", help="drop probability per datagram")
    p.add_argument("--delay", type=float, default=0.0, metavar="MS", help="one-way delay added, each direction")
    p.add_argument("--jitter", type=float, default=0.0, metavar="MS", help="+- uniform spread of the delay")
    p.add_argument("--dup", type=float, default=0.0, metavar="P", help="duplication probability")
    p.add_argument(
        "--reorder",
        type=float,
        default=0.0,
        metavar="P",
        help="probability a datagram is held back 20 ms (later ones overtake it)",
    )
    p.add_argument(
        "--garbage", type=float, default=0.0, metavar="P", help="probability a random datagram is injected before one"
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the impairment's random draws")
    p.add_argument("--queue", type=int, default=4096, metavar="N", help="datagrams in flight per direction")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S wall seconds (default: until interrupted)",
    )
    p.add_argument(
        "--start-paused",
        action="store_true",
        help="relay untouched until the first SIGUSR1; each SIGUSR1 toggles the impairment",
    )
    p.add_argument(
        "--stats",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the counters as JSON at exit (default: printed only)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    try:
        listen = parse_host_port(args.listen)
        forward = parse_host_port(args.forward)
        imp = Impairment(
            loss=args.loss,
            delay_ms=args.delay,
            jitter_ms=args.jitter,
            dup=args.dup,
            reorder=args.reorder,
            garbage=args.garbage,
        )
        relay = ImpairRelay(listen, forward, imp, seed=args.seed, max_queue=args.queue)
    except ValueError as exc:
        raise SpecError(f"offboard impair: {exc}") from None
    try:
        relay.open()
    except OSError as exc:
        print(f"offboard impair: cannot bind {args.listen}: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: relay.request_stop())
    relay.active = not args.start_paused

    def toggle(*_):
        relay.active = not relay.active
        print(f"impair: {'on' if relay.active else 'paused'}", flush=True)

    signal.signal(signal.SIGUSR1, toggle)
    host, port = relay.listen_address
    print(f"impair: {host}:{port} <-> {forward[0]}:{forward[1]} ({imp.describe()}, seed {args.seed})", flush=True)
    try:
        relay.run(args.duration)
    finally:
        relay.close()
        print(relay.summary(), flush=True)
        if args.stats is not None:
            tmp = args.stats.with_suffix(args.stats.suffix + ".tmp")
            tmp.write_text(json.dumps(relay.counters(), indent=2))
            os.replace(tmp, args.stats)
    return 0
