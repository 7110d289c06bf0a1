"""End a live flight with a landing: `offboard land [--vehicle-id ID] [--wait]`.

Published on <prefix>/<vehicle-id>/cmd/land.

Exit codes as `offboard goto`'s: 0 accepted (with --wait: landing), 1 timed out, 2 bad arguments,
3 refused.
"""

from __future__ import annotations

from offboard.commands.goto import add_command_args, fresh_seq, send
from offboard.live.commands import Land


def register(sub) -> None:
    p = sub.add_parser("land", help="end a live flight with a landing", description=__doc__)
    add_command_args(p, "wait until the live state says landing")
    p.set_defaults(func=main)


def main(args) -> int:
    return send(args, Land(args.vehicle_id, args.seq if args.seq is not None else fresh_seq()))
