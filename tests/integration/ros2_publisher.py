"""A stand-in ROS 2 sender for tests: goal_pose and plan published as rmw_zenoh would, on a zenoh
session the test owns, written from the conventions (keys, attachments, Jazzy's type hashes)
without the code under test. Arguments are local NED with yaw NED (the Goal's frame); the
messages carry them in odom, ENU, as a ROS 2 planner would."""

from __future__ import annotations

import math
import struct
import time

from rosbags.typesys import Stores, get_typestore

# what `ros2 topic info -v` gives on Jazzy
POSE_STAMPED_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
PATH_HASH = "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b"
_STORE = get_typestore(Stores.ROS2_JAZZY)
_T = _STORE.types
_GID = bytes(range(16))  # a fixed sender gid: the receiver does not check it


def goal_pose_key(vehicle_id: str, domain_id: int = 0) -> str:
    return f"{domain_id}/{vehicle_id}/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED_HASH}"


def plan_key(vehicle_id: str, domain_id: int = 0) -> str:
    return f"{domain_id}/{vehicle_id}/plan/nav_msgs::msg::dds_::Path_/{PATH_HASH}"


def _header(stamp_ns: int, frame_id: str):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _T["std_msgs/msg/Header"](stamp=_T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id)


def pose_stamped(north_m, east_m, down_m, yaw_ned_rad, stamp_ns: int = 0, frame_id: str = "odom"):
    """NED + yaw NED -> a PoseStamped in ENU: x east, y north, z up, heading CCW from east."""
    half = 0.5 * (math.pi / 2 - float(yaw_ned_rad))
    return _T["geometry_msgs/msg/PoseStamped"](
        header=_header(stamp_ns, frame_id),
        pose=_T["geometry_msgs/msg/Pose"](
            position=_T["geometry_msgs/msg/Point"](x=float(east_m), y=float(north_m), z=-float(down_m)),
            orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
        ),
    )


def goal_pose_cdr(north_m, east_m, down_m, yaw_ned_rad, stamp_ns: int = 0, frame_id: str = "odom") -> bytes:
    msg = pose_stamped(north_m, east_m, down_m, yaw_ned_rad, stamp_ns, frame_id)
    return bytes(_STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def plan_cdr(points, start_ns: int = 0, frame_id: str = "odom") -> bytes:
    """points: (t_s, north_m, east_m, down_m, yaw_ned_rad); each pose stamped start + t_s."""
    poses = [pose_stamped(n, e, d, yaw, start_ns + int(round(t * 1e9)), frame_id) for t, n, e, d, yaw in points]
    msg = _T["nav_msgs/msg/Path"](header=_header(start_ns, frame_id), poses=poses)
    return bytes(_STORE.serialize_cdr(msg, "nav_msgs/msg/Path"))


def _put(session, key: str, cdr: bytes, seq: int) -> None:
    attachment = struct.pack("<qqB", seq, time.time_ns(), 16) + _GID
    session.put(key, cdr, attachment=attachment)


def publish_goal_pose(session, vehicle_id: str, n, e, d, yaw, *, seq: int = 1, domain_id: int = 0) -> None:
    """One geometry_msgs/PoseStamped on /<vehicle_id>/goal_pose (frame odom, stamped now)."""
    _put(session, goal_pose_key(vehicle_id, domain_id), goal_pose_cdr(n, e, d, yaw, time.time_ns()), seq)


def publish_plan(session, vehicle_id: str, points, *, seq: int = 1, domain_id: int = 0) -> None:
    """One nav_msgs/Path on /<vehicle_id>/plan; points (t_s, n, e, d, yaw NED) from now."""
    _put(session, plan_key(vehicle_id, domain_id), plan_cdr(points, time.time_ns()), seq)


def wait_for_subscriber(session, vehicle_id: str, topic: str, timeout_s: float = 10.0, domain_id: int = 0) -> bool:
    """Until an rmw_zenoh subscription (an MS token) on /<vehicle_id>/<topic> is alive: a put
    before it would reach no one."""
    chunk = f"/MS/%/%{vehicle_id}/"
    mangled = f"/%{vehicle_id}%{topic}/"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.liveliness().get(f"@ros2_lv/{domain_id}/**", timeout=1.0):
            key = str(reply.ok.key_expr) if reply.ok is not None else ""
            if chunk in key and mangled in key:
                return True
        time.sleep(0.1)
    return False


def _points(text: str) -> list[tuple[float, ...]]:
    """'t,n,e,d,yaw;t,n,e,d,yaw;...' -> rows."""
    return [tuple(float(v) for v in row.split(",")) for row in text.split(";") if row.strip()]


def main(argv=None) -> int:
    """A sender process: `python -m tests.integration.ros2_publisher --connect EP goal N E D YAW`
    or `... plan 't,n,e,d,yaw;...'`; waits for the subscription's token, publishes once, exits
    0 (2: no subscriber within --wait-s)."""
    import argparse

    from offboard.telemetry.session import ZenohOptions, open_session

    ap = argparse.ArgumentParser(prog="ros2_publisher")
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--vehicle-id", default="v0")
    ap.add_argument("--domain-id", type=int, default=0)
    ap.add_argument("--wait-s", type=float, default=10.0)
    ap.add_argument("what", choices=("goal", "plan"))
    ap.add_argument("values", nargs="+")
    args = ap.parse_args(argv)
    session = open_session(ZenohOptions(connect=tuple(args.connect)))
    try:
        topic = "goal_pose" if args.what == "goal" else "plan"
        if not wait_for_subscriber(session, args.vehicle_id, topic, args.wait_s, args.domain_id):
            print(f"no subscription on /{args.vehicle_id}/{topic} within {args.wait_s} s", flush=True)
            return 2
        if args.what == "goal":
            n, e, d, yaw = (float(v) for v in args.values)
            publish_goal_pose(session, args.vehicle_id, n, e, d, yaw, domain_id=args.domain_id)
        else:
            publish_plan(session, args.vehicle_id, _points(" ".join(args.values)), domain_id=args.domain_id)
        time.sleep(0.3)  # let the sample leave before the session closes
        print(f"published {topic}", flush=True)
        return 0
    finally:
        session.close()


if __name__ == "__main__":
    raise SystemExit(main())
