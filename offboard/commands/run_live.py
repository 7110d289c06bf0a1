"""`offboard run --live`: the flags, and the live reference, inbox and ROS 2 input they open.

    add_args(parser); check(args)
    LiveWiring.build(args, config, scenario, limits, log) -> (wiring, scenario on the live reference)
      .open(zenoh_session)   the inbox (and with --ros2 the ROS 2 input feeding it)
      .control               the flight/live.py LiveControl the loop drives
      .close()

The reference model starts at the scenario's (lifted) start, where the approach leaves the
vehicle, so going live is a hold where the reference already is; the stack is built on it once.
"""

from __future__ import annotations

import math
from dataclasses import replace

from flightspec import SpecError
from offboard.flight.live import CheckLimits, LiveControl, LiveSettings


def add_args(p) -> None:
    p.add_argument(
        "--live",
        action="store_true",
        help="after take-off and the approach, hold and fly the goals, trajectories, hold and land "
        "requests that arrive (offboard goto / send-trajectory / hold / land, ROS 2 with --ros2) "
        "until --duration, Ctrl-C or a land request (docs/live.md)",
    )
    p.add_argument(
        "--live-timeout",
        type=float,
        default=None,
        metavar="S",
        help="with --live: no command for S seconds -> hold where the reference is, and say so (default: never)",
    )
    p.add_argument(
        "--live-tolerance",
        type=float,
        default=0.1,
        metavar="M",
        help="with --live: a goal counts as arrived within M metres, the reference at rest (default 0.1)",
    )


def check(args) -> None:
    for name in ("live_timeout", "live_tolerance"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SpecError(f"--{name.replace('_', '-')}: must be a positive number, got {value}")
    if not args.live and args.live_timeout is not None:
        raise SpecError("--live-timeout: needs --live")
    if args.live and args.trajectory is not None:
        raise SpecError("--live: flies what arrives; send a CSV with `offboard send-trajectory`, not --trajectory")


class LiveWiring:
    def __init__(self, args, reference, control: LiveControl, inbox, log):
        self.args = args
        self.reference = reference
        self.control = control
        self.inbox = inbox
        self.ros2 = None
        self._log = log

    @classmethod
    def build(cls, args, config, scenario, limits, log):
        try:
            from offboard.live.reference import LiveLimits, LiveReference
        except ImportError as exc:
            raise SpecError(f"--live: the live input is not installed here ({exc})") from None
        from offboard.live.commands import validate

        mu_max = config.controller.mu_max
        live_limits = LiveLimits.from_vehicle(config.vehicle, mu_max)
        reference = LiveReference(list(scenario.eta0), 0.0, live_limits)
        settings = LiveSettings(
            vehicle_id=str(args.vehicle_id), timeout_s=args.live_timeout, tolerance_m=args.live_tolerance
        )
        check_limits = CheckLimits(min_altitude_m=limits.min_altitude_m, geofence=limits.geofence)

        def check(cmd):
            return validate(cmd, limits, limits.geofence, max_speed_m_s=live_limits.speed_m_s)

        wiring = cls(args, reference, None, None, log)
        wiring.limits = (live_limits, check_limits, settings, check)
        return wiring, replace(scenario, reference=reference.reference)

    def open(self, zenoh_session=None) -> None:
        """The inbox on the telemetry's session (its own without one). Never fails the flight: an
        inbox that cannot open warns, and the vehicle holds."""
        from offboard.live.inbox import LiveInbox

        live_limits, check_limits, settings, check = self.limits
        args = self.args
        self.inbox = LiveInbox(
            str(args.vehicle_id), _zenoh_options(args), prefix=args.telemetry_prefix, session=zenoh_session
        )
        self.control = LiveControl(
            self.reference, self.inbox, check_limits, settings, self._log, live_limits.speed_m_s, validate=check
        )
        try:
            self.inbox.open()
            self._log(f"live: commands on {args.telemetry_prefix}/{args.vehicle_id}/cmd/*")
        except Exception as exc:  # noqa: BLE001
            self._log(f"live: the inbox did not open ({exc}); holding")
        if getattr(args, "ros2", False):
            try:
                from offboard.live.ros2 import Ros2LiveInput

                domain = {} if args.ros_domain_id is None else {"domain_id": args.ros_domain_id}
                self.ros2 = Ros2LiveInput(str(args.vehicle_id), self.inbox.push, **domain)
                self.ros2.open(zenoh_session if zenoh_session is not None else self.inbox._session)
                self.control.state_outputs.append(self.ros2)
                self._log(f"live: ROS 2 input on /{args.vehicle_id}/goal_pose and /{args.vehicle_id}/plan")
            except Exception as exc:  # noqa: BLE001
                self._log(f"live: no ROS 2 input ({exc})")
                self.ros2 = None

    def close(self) -> None:
        for part in (self.ros2, self.inbox):
            if part is None:
                continue
            try:
                part.close()
            except Exception as exc:  # noqa: BLE001
                self._log(f"live: closing {type(part).__name__}: {exc}")
        if self.inbox is not None:
            self._log(f"live: inbox {self.inbox.summary()}")


def _zenoh_options(args):
    from offboard.telemetry.session import ZenohOptions

    return ZenohOptions.from_args(args)
