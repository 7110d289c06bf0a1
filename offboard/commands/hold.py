"""Stop where the reference is and hold: `offboard hold [--vehicle-id ID] [--wait]`.

Published on <prefix>/<vehicle-id>/cmd/hold.

Exit codes as `offboard goto`'s: 0 accepted (with --wait: holding), 1 timed out, 2 bad arguments,
3 refused.
"""

from __future__ import annotations

from offboard.commands.goto import add_command_args, fresh_seq, send
from offboard.live.commands import Hold


def register(sub) -> None:
    p = sub.add_parser("hold", help="stop where the reference is and hold (a live vehicle)", description=__doc__)
    add_command_args(p, "wait until the live state says holding")
    p.set_defaults(func=main)


def main(args) -> int:
    return send(args, Hold(args.vehicle_id, args.seq if args.seq is not None else fresh_seq()))
