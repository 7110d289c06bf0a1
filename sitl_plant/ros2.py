"""`sitl-plant --ros2`: the ground truth as standard ROS 2 messages over Zenoh (rmw_zenoh keys).

    node /<id>/sitl_plant
    /<id>/truth/odom          nav_msgs/Odometry          true state: pose in odom (ENU), twist in
                                                         truth/base_link (FLU, yaw-rotated), m, m/s, rad/s
    /<id>/truth/disturbance   geometry_msgs/TwistStamped applied d (eq. 40), command units, frame truth/base_link

The child frame is `truth/base_link` so the truth never fights the controller's `base_link`
on a shared TF tree. Wire conventions and message builders are flightspec/ros2 (shared with the
companion on purpose: the packages never import each other). The queue and thread are
TruthPublisher's; with --zenoh too, both share one zenoh session.
"""

from __future__ import annotations

import os
import sys

from flightspec.ros2 import messages as msgs
from flightspec.ros2.rmw_zenoh import Ros2Node, check_domain_id, check_name
from sitl_plant.telemetry import TruthPublisher, default_vehicle_id

NODE_NAME = "sitl_plant"
TRUTH_BASE_FRAME = "truth/base_link"


def add_args(ap) -> None:
    g = ap.add_argument_group("ROS 2 truth (rmw_zenoh-compatible, no ROS install)")
    g.add_argument(
        "--ros2", action="store_true", help="publish the truth as nav_msgs/Odometry under /<vehicle-id>/truth/"
    )
    g.add_argument(
        "--ros-domain-id", type=int, default=None, metavar="N", help="ROS domain id (default $ROS_DOMAIN_ID, else 0)"
    )


class Ros2Truth(TruthPublisher):
    def __init__(
        self, vehicle_id: str, connect=(), listen=(), config_file=None, *, domain_id: int | None = None, session=None
    ):
        super().__init__(vehicle_id, connect, listen, config_file)
        msgs.typestore()
        self.namespace = check_name(f"/{vehicle_id}", "--vehicle-id (the ROS 2 namespace)")
        env = os.environ.get("ROS_DOMAIN_ID", "")
        self.domain_id = check_domain_id(domain_id if domain_id is not None else (int(env) if env.isdigit() else 0))
        self._shared = session
        self._node = None

    def _connect(self):
        return self._shared if self._shared is not None else super()._connect()

    def _declare(self) -> None:
        self._node = Ros2Node(self._session, NODE_NAME, self.namespace, self.domain_id).open()
        for topic, msgtype in (("truth/odom", msgs.ODOMETRY), ("truth/disturbance", msgs.TWIST_STAMPED)):
            self._pubs[topic] = self._node.publisher(topic, msgtype, msgs.type_hash(msgtype))

    def _emit(self, item) -> None:
        _seq, _t_s, stamp_s, eta, nu, d, _t_dist, _mode, _armed = item
        stamp_ns = int(stamp_s * 1e9)
        self._pubs["truth/odom"].put(
            msgs.serialize(msgs.odometry(stamp_ns, eta, nu, child_frame_id=TRUTH_BASE_FRAME), msgs.ODOMETRY), stamp_ns
        )
        self._pubs["truth/disturbance"].put(
            msgs.serialize(msgs.twist_stamped(stamp_ns, d, TRUTH_BASE_FRAME), msgs.TWIST_STAMPED), stamp_ns
        )

    def _release(self) -> None:
        if self._node is not None:
            self._node.close()
            self._node = None
        self._pubs = {}
        if self._shared is None:
            super()._release()
        self._session = None


class TruthTee:
    """The JSON truth and the ROS 2 truth from one loop call; the ROS one closes first."""

    def __init__(self, ros2: Ros2Truth, json_truth: TruthPublisher | None):
        self.ros2, self.json = ros2, json_truth

    def publish(self, *args) -> None:
        self.ros2.publish(*args)
        if self.json is not None:
            self.json.publish(*args)

    def close(self) -> None:
        self.ros2.close()
        if self.json is not None:
            self.json.close()

    def summary(self) -> dict:
        return {**(self.json.summary() if self.json is not None else {}), "ros2": self.ros2.summary()}


def attach(args, truth_pub: TruthPublisher | None):
    """truth_pub unchanged without --ros2; else a TruthTee (None if the flags are bad: exit 2)."""
    if not getattr(args, "ros2", False):
        return truth_pub
    vid = args.vehicle_id or default_vehicle_id(args.instance)
    try:
        ros2 = Ros2Truth(
            vid,
            args.zenoh_connect,
            args.zenoh_listen,
            args.zenoh_config,
            domain_id=args.ros_domain_id,
            session=getattr(truth_pub, "_session", None),
        )
    except (ValueError, RuntimeError) as exc:
        print(f"sitl-plant: --ros2: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return TruthTee(ros2.open(), truth_pub)
