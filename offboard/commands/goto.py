"""Send a live goal to a flying vehicle (`offboard run --live`) and wait for its answer.

    offboard goto N E D [--yaw RAD] [--speed M_S] [--wait] [--timeout S] [--tolerance M]

N E D: local NED metres (as LOCAL_POSITION_NED; D is negative above home). The command goes to
<prefix>/<vehicle-id>/cmd/goal with a fresh seq; the vehicle answers on live/ack. With --wait the
command also waits until the vehicle's live/state says `arrived` for that seq, or its telemetry
state is within --tolerance of the goal.

Exit codes (the same for hold, land and send-trajectory):
    0  accepted (with --wait: and arrived / holding / landing)
    1  timed out: no vehicle subscribed, no acknowledgement, or not there yet (says which)
    2  bad arguments, a bad file or no Zenoh session
    3  refused by the vehicle (the reason is printed)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

from offboard.live.commands import Goal, ack_from_json, kind_of, parse_json, to_json
from offboard.live.inbox import ACK, STATE, cmd_key
from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, add_zenoh_args, open_session

EXIT_OK, EXIT_TIMEOUT, EXIT_USAGE, EXIT_REFUSED = 0, 1, 2, 3
WAIT_FOR = {"goal": "arrived", "trajectory": "arrived", "hold": "holding", "land": "landing"}


def add_command_args(p: argparse.ArgumentParser, wait_help: str) -> None:
    p.add_argument("--vehicle-id", default=schema.default_vehicle_id(0), help="vehicle to command (%(default)s)")
    p.add_argument("--prefix", default=schema.DEFAULT_PREFIX, help="controller key prefix (%(default)s)")
    p.add_argument("--seq", type=int, default=None, help="sequence number (default: fresh, from the clock)")
    p.add_argument("--wait", action="store_true", help=wait_help)
    p.add_argument("--timeout", type=float, default=10.0, help="give up after S seconds (%(default)s)")
    add_zenoh_args(p)


def register(sub) -> None:
    p = sub.add_parser("goto", help="fly a live vehicle to a local NED point", description=__doc__)
    p.add_argument("north_m", type=float, metavar="N", help="north (m, local NED)")
    p.add_argument("east_m", type=float, metavar="E", help="east (m, local NED)")
    p.add_argument("down_m", type=float, metavar="D", help="down (m, local NED; negative above home)")
    p.add_argument("--yaw", type=float, default=None, metavar="RAD", help="heading, NED (default: keep)")
    p.add_argument("--speed", type=float, default=None, metavar="M_S", help="approach speed cap (default: limit)")
    p.add_argument("--tolerance", type=float, default=0.3, metavar="M", help="arrival distance (%(default)s m)")
    add_command_args(p, "wait until the vehicle has arrived")
    p.set_defaults(func=main)


def fresh_seq() -> int:
    """Microseconds since the epoch: increases from one invocation to the next."""
    return time.time_ns() // 1000


def main(args: argparse.Namespace) -> int:
    seq = args.seq if args.seq is not None else fresh_seq()
    goal = Goal(args.vehicle_id, seq, args.north_m, args.east_m, args.down_m, args.yaw, args.speed)
    return send(args, goal, target_ned_m=(args.north_m, args.east_m, args.down_m), tolerance_m=args.tolerance)


class _Answers:
    """What the vehicle says back, gathered on Zenoh's threads."""

    def __init__(self, seq: int, target_enu_m, tolerance_m: float):
        self.seq, self.target_enu_m, self.tolerance_m = seq, target_enu_m, tolerance_m
        self.ack = None
        self.state: dict | None = None
        self.distance_m: float | None = None
        self.changed = threading.Event()

    def on_ack(self, sample) -> None:
        try:
            ack = ack_from_json(sample.payload.to_bytes())
        except (ValueError, KeyError, TypeError):
            return
        if ack.seq == self.seq:
            self.ack = ack
            self.changed.set()

    def on_state(self, sample) -> None:
        try:
            self.state = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        self.changed.set()

    def on_telemetry(self, sample) -> None:
        if self.target_enu_m is None:
            return
        try:
            eta = json.loads(sample.payload.to_bytes())["eta"][:3]
            self.distance_m = math.dist([float(v) for v in eta], self.target_enu_m)
        except (ValueError, KeyError, TypeError, IndexError):
            return
        self.changed.set()

    def done(self, kind: str) -> bool:
        st = self.state or {}
        if st.get("state") == WAIT_FOR[kind] and st.get("seq") == self.seq:
            return True
        return self.distance_m is not None and self.distance_m <= self.tolerance_m


def _wait(answers: _Answers, until: float, ready) -> bool:
    while not ready():
        left = until - time.monotonic()
        if left <= 0:
            return False
        answers.changed.wait(min(left, 0.1))
        answers.changed.clear()
    return True


def send(args, cmd, *, target_ned_m=None, tolerance_m: float = 0.3) -> int:
    """Publish `cmd`, wait for its ack (and with --wait its arrival); print the outcome."""
    kind = kind_of(cmd)
    name = f"offboard {args.command}"
    payload = to_json(cmd)
    check = parse_json(kind, payload, cmd.vehicle_id)  # what the vehicle will read
    if not isinstance(check, type(cmd)):
        print(f"{name}: {check.reason}", file=sys.stderr)
        return EXIT_USAGE
    if args.timeout is None or not args.timeout > 0:
        print(f"{name}: --timeout must be positive", file=sys.stderr)
        return EXIT_USAGE
    try:
        schema.check_vehicle_id(cmd.vehicle_id)
        schema.check_prefix(args.prefix)
        session = open_session(ZenohOptions.from_args(args))
    except (ZenohSetupError, schema.SchemaError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    target_enu = None if target_ned_m is None else [target_ned_m[1], target_ned_m[0], -target_ned_m[2]]
    answers = _Answers(cmd.seq, target_enu, tolerance_m)
    vid, prefix = cmd.vehicle_id, args.prefix
    until = time.monotonic() + args.timeout
    try:
        subs = [session.declare_subscriber(schema.key(prefix, vid, ACK), answers.on_ack)]
        if args.wait:
            subs.append(session.declare_subscriber(schema.key(prefix, vid, STATE), answers.on_state))
            subs.append(session.declare_subscriber(schema.key(prefix, vid, "state"), answers.on_telemetry))
        key = cmd_key(prefix, vid, kind)
        pub = session.declare_publisher(key)
        if not _wait(answers, until, lambda: bool(pub.matching_status.matching)):
            print(f"{name}: timed out after {args.timeout:g} s: no vehicle subscribed to {key}", file=sys.stderr)
            return EXIT_TIMEOUT
        answers.distance_m = None  # only telemetry after the command counts
        pub.put(payload)
        if not _wait(answers, until, lambda: answers.ack is not None):
            print(f"{name}: timed out after {args.timeout:g} s: no acknowledgement of seq {cmd.seq}", file=sys.stderr)
            return EXIT_TIMEOUT
        ack = answers.ack
        if not ack.accepted:
            r = ack.refusal
            print(f"{vid} {kind} seq {cmd.seq}: refused ({r.kind if r else '?'}): {r.reason if r else ''}")
            return EXIT_REFUSED
        print(f"{vid} {kind} seq {cmd.seq}: accepted")
        if not args.wait:
            return EXIT_OK
        if not _wait(answers, until, lambda: answers.done(kind)):
            st = (answers.state or {}).get("state", "no live state")
            dist = "" if answers.distance_m is None else f", {answers.distance_m:.2f} m from the goal"
            print(
                f"{name}: timed out after {args.timeout:g} s: not {WAIT_FOR[kind]} (state {st}{dist})", file=sys.stderr
            )
            return EXIT_TIMEOUT
        print(f"{vid} {kind} seq {cmd.seq}: {WAIT_FOR[kind]}")
        return EXIT_OK
    finally:
        session.close()
