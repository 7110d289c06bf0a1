"""`offboard run --ros2 / --foxglove`: the live outputs beside the JSON telemetry, from CLI flags.

    --ros2                 ROS 2 messages over Zenoh, rmw_zenoh-compatible (Ros2Sink)
    --ros-domain-id N      ROS domain (default $ROS_DOMAIN_ID, else 0)
    --foxglove [PORT]      a live Foxglove WebSocket on PORT (default 8765; 0 picks a free one)
    --foxglove-host HOST   address it binds (default 127.0.0.1: this machine only)

LiveOutputs opens them (sharing the JSON sink's zenoh session when it has one), `tee()` fans
a step out to every sink, and `close()` closes them before the session's owner closes it.
"""

from __future__ import annotations

import argparse

from flightspec import SpecError
from offboard.telemetry.session import ZenohOptions
from offboard.telemetry.sink import StepSample


def add_live_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("ROS 2 and Foxglove (docs/telemetry.md)")
    g.add_argument(
        "--ros2",
        action="store_true",
        help="also publish standard ROS 2 messages over Zenoh (rmw_zenoh keys; ros2 topic list sees them)",
    )
    g.add_argument(
        "--ros-domain-id",
        type=int,
        default=None,
        metavar="N",
        help="ROS domain id of --ros2 (default $ROS_DOMAIN_ID, else 0)",
    )
    g.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve a live Foxglove WebSocket on PORT (default 8765)",
    )
    g.add_argument(
        "--foxglove-host",
        default="127.0.0.1",
        metavar="HOST",
        help="address the Foxglove server binds (default 127.0.0.1)",
    )


class TeeSink:
    """Hands every step to each sink (each returns at once)."""

    def __init__(self, sinks):
        self.sinks = tuple(sinks)

    def publish(self, sample: StepSample) -> None:
        for s in self.sinks:
            s.publish(sample)

    def close(self) -> None:
        for s in self.sinks:
            s.close()


class LiveOutputs:
    def __init__(self, sinks=(), log=print):
        self.sinks = list(sinks)
        self._log = log

    @classmethod
    def open(cls, args, scenario, duration_s: float, rate_hz: float, log=print, zenoh_sink=None) -> LiveOutputs:
        """Raises SpecError for bad flags or a missing extra; a transport that fails to start
        only warns (the flight goes on, the sink counts what it could not send)."""
        out = cls(log=log)
        common = dict(reference=scenario.reference, duration_s=duration_s, rate_hz=rate_hz)
        try:
            if getattr(args, "ros2", False):
                from offboard.telemetry.ros2_sink import Ros2Sink

                if args.ros_domain_id is not None and not 0 <= args.ros_domain_id <= 232:
                    raise SpecError(f"--ros-domain-id: must be 0-232, got {args.ros_domain_id}")
                shared = getattr(zenoh_sink, "session", None)
                sink = Ros2Sink(
                    args.vehicle_id,
                    ZenohOptions.from_args(args),
                    domain_id=args.ros_domain_id,
                    session=shared,
                    **common,
                ).open()
                out.sinks.append(sink)
                if sink.unavailable is None:
                    log(
                        f"ROS 2: node /{args.vehicle_id}/offboard on domain {sink.domain_id}, "
                        f"topics /{args.vehicle_id}/odom, cmd_vel, reference/..., estimate/..., solver/timing, /tf"
                    )
            if getattr(args, "foxglove", None) is not None:
                from offboard.telemetry.foxglove_sink import FoxgloveSink

                sink = FoxgloveSink(args.vehicle_id, args.foxglove, args.foxglove_host, **common).open()
                out.sinks.append(sink)
                if sink.unavailable is None:
                    log(f"foxglove: live at {sink.url} (Foxglove: Open connection -> Foxglove WebSocket)")
        except (ImportError, RuntimeError, ValueError) as exc:
            out.close()
            raise SpecError(str(exc)) from None
        return out

    def tee(self, sink):
        return TeeSink([sink, *self.sinks]) if self.sinks else sink

    def counters(self) -> dict:
        return {s.transport: s.counters() for s in self.sinks}

    def close(self) -> None:
        for s in self.sinks:
            s.close()
            self._log(f"{s.transport}: {s.summary()}")
        self.sinks = []
