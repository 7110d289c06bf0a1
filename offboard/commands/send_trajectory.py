"""Send a timed trajectory to a live vehicle: the CSV `offboard run --trajectory` reads.

    offboard send-trajectory FILE.csv [--vehicle-id ID] [--wait] [--timeout S]

The file's body goes as is to <prefix>/<vehicle-id>/cmd/trajectory ({"csv": ...}); it is read
here first with the same reader, so a bad file fails before anything is sent. Times count from
the trajectory's first row. Exit codes as `offboard goto`'s: 0 accepted (with --wait: arrived
at the last row), 1 timed out, 2 bad arguments or file, 3 refused.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from offboard.commands.goto import add_command_args, fresh_seq, send
from offboard.live.commands import Refusal, parse_json


def register(sub) -> None:
    p = sub.add_parser("send-trajectory", help="fly a live vehicle along a CSV trajectory", description=__doc__)
    p.add_argument("file", type=Path, metavar="FILE.csv", help="t_s,x_m,y_m,z_m,yaw_rad rows (ENU, as --trajectory)")
    p.add_argument("--tolerance", type=float, default=0.3, metavar="M", help="arrival distance (%(default)s m)")
    add_command_args(p, "wait until the vehicle has flown to the last row")
    p.set_defaults(func=main)


def main(args) -> int:
    try:
        text = args.file.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"offboard send-trajectory: {args.file}: cannot read: {exc}", file=sys.stderr)
        return 2
    seq = args.seq if args.seq is not None else fresh_seq()
    body = json.dumps({"vehicle_id": args.vehicle_id, "seq": seq, "csv": text}).encode()
    traj = parse_json("trajectory", body, args.vehicle_id)
    if isinstance(traj, Refusal):
        print(f"offboard send-trajectory: {traj.reason.replace('trajectory csv', str(args.file))}", file=sys.stderr)
        return 2
    last = traj.points[-1]
    return send(args, traj, target_ned_m=(last.north_m, last.east_m, last.down_m), tolerance_m=args.tolerance)
