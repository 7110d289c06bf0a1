"""Live input over ROS 2 (rmw_zenoh, no ROS install): goal_pose and plan in, the live state out.

A ROS 2 machine with `RMW_IMPLEMENTATION=rmw_zenoh_cpp` sees a node `/<id>/offboard_live`:

    /<id>/goal_pose    geometry_msgs/msg/PoseStamped  subscribed; frame odom (ENU) -> a Goal
    /<id>/plan         nav_msgs/msg/Path              subscribed; frame odom, pose stamps as timing -> a Trajectory
    /<id>/live_state   std_msgs/msg/String            published; JSON {"vehicle_id", "state", "stamp_s", ...}

Every sample becomes a Goal, a Trajectory or a Refusal handed to one sink callable (the
Zenoh inbox's push): decoding errors and frames we cannot trust are refused with the reason,
counted, never raised. Validation against the vehicle's limits happens after the sink.
Wire conventions (keys, tokens, attachments, type hashes): flightspec/ros2/rmw_zenoh.py.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable

from flightspec.ros2 import messages as msgs
from flightspec.ros2 import rmw_zenoh as rz
from offboard.frames import yaw_enu_to_ned_rad
from offboard.live.commands import Goal, LiveState, Refusal, Trajectory, TrajectoryPoint, state_body
from offboard.telemetry.ros2_sink import domain_id_from_env

NODE_NAME = "offboard_live"
GOAL_TOPIC, PLAN_TOPIC, STATE_TOPIC = "goal_pose", "plan", "live_state"
STRING = "std_msgs/msg/String"
SUBSCRIBED = {GOAL_TOPIC: msgs.POSE_STAMPED, PLAN_TOPIC: msgs.PATH}
ACCEPTED_FRAME = msgs.ODOM_FRAME
QUATERNION_ZERO = 1e-9  # a quaternion this short means "no heading asked"
MAX_PLAN_POSES = 20_000  # as many points as the Zenoh side accepts in one trajectory
MAX_CDR_BYTES = 4 << 20  # such a plan fits; more is refused unread
NODE_ID = 1  # the telemetry node (Ros2Sink) is 0 when both share a session
FIRST_ENTITY_ID = 100  # above the telemetry node's entity ids, for the same reason

log = logging.getLogger(__name__)


# --- pure conversions ---------------------------------------------------------------------


def yaw_ned_from_quaternion(x: float, y: float, z: float, w: float) -> float | None:
    """An odom (ENU) orientation -> heading NED (rad, CW from north); None for a zero quaternion."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm < QUATERNION_ZERO:
        return None
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return yaw_enu_to_ned_rad(msgs.yaw_from_quaternion(x, y, z, w))


def quaternion_from_yaw_ned(yaw_ned_rad: float) -> tuple[float, float, float, float]:
    """Heading NED -> the odom (ENU) quaternion (x, y, z, w) a ROS 2 sender puts in a pose."""
    return msgs.quaternion_from_yaw(math.pi / 2 - float(yaw_ned_rad))


def ned_from_enu_point(x_east_m: float, y_north_m: float, z_up_m: float) -> tuple[float, float, float]:
    return float(y_north_m), float(x_east_m), -float(z_up_m)


def _check_frame(frame_id: str, what: str, allow_empty: bool = False) -> Refusal | None:
    if frame_id == ACCEPTED_FRAME or (allow_empty and frame_id == ""):
        return None
    return Refusal(
        "malformed",
        f"{what} frame_id {frame_id!r}: only {ACCEPTED_FRAME!r} (ENU, the vehicle's local frame) is accepted",
    )


def _pose_ned(pose) -> tuple[float, float, float, float | None] | Refusal:
    p, q = pose.position, pose.orientation
    values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        return Refusal("non_finite", f"pose has NaN or inf: position {(p.x, p.y, p.z)}, orientation {values[3:]}")
    return (*ned_from_enu_point(p.x, p.y, p.z), yaw_ned_from_quaternion(q.x, q.y, q.z, q.w))


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _decode(cdr: bytes, msgtype: str):
    if len(cdr) > MAX_CDR_BYTES:
        return Refusal("malformed", f"{len(cdr)} bytes: at most {MAX_CDR_BYTES} are read")
    try:
        return msgs.deserialize(cdr, msgtype)
    except Exception as exc:  # rosbags raises SerdeError, struct errors, UnicodeDecodeError...
        return Refusal("malformed", f"not a {msgtype} in CDR ({len(cdr)} bytes): {exc}")


def goal_from_cdr(cdr: bytes, vehicle_id: str, seq: int) -> Goal | Refusal:
    """A geometry_msgs/msg/PoseStamped in odom -> a Goal in local NED."""
    msg = _decode(cdr, msgs.POSE_STAMPED)
    if isinstance(msg, Refusal):
        return msg
    bad = _check_frame(msg.header.frame_id, "goal_pose")
    if bad:
        return bad
    ned = _pose_ned(msg.pose)
    if isinstance(ned, Refusal):
        return ned
    n, e, d, yaw = ned
    return Goal(vehicle_id=vehicle_id, seq=seq, north_m=n, east_m=e, down_m=d, yaw_ned_rad=yaw)


def trajectory_from_cdr(cdr: bytes, vehicle_id: str, seq: int) -> Trajectory | Refusal:
    """A nav_msgs/msg/Path in odom -> a Trajectory; each pose's header stamp is its time,
    counted from the first pose's."""
    msg = _decode(cdr, msgs.PATH)
    if isinstance(msg, Refusal):
        return msg
    bad = _check_frame(msg.header.frame_id, "plan")
    if bad:
        return bad
    if not 2 <= len(msg.poses) <= MAX_PLAN_POSES:
        return Refusal("malformed", f"plan has {len(msg.poses)} poses: a trajectory takes 2 to {MAX_PLAN_POSES}")
    t0_ns = _stamp_ns(msg.poses[0].header)
    points, last_ns = [], None
    for i, stamped in enumerate(msg.poses):
        bad = _check_frame(stamped.header.frame_id, f"plan pose {i}", allow_empty=True)
        if bad:
            return bad
        stamp = _stamp_ns(stamped.header)
        if last_ns is not None and stamp <= last_ns:
            return Refusal(
                "malformed",
                f"plan pose {i} stamp {stamp * 1e-9:.9f} s is not after pose {i - 1}'s {last_ns * 1e-9:.9f} s: "
                "the header stamps time the plan and must increase",
            )
        ned = _pose_ned(stamped.pose)
        if isinstance(ned, Refusal):
            return Refusal(ned.kind, f"plan pose {i}: {ned.reason}")
        points.append(TrajectoryPoint((stamp - t0_ns) * 1e-9, *ned))
        last_ns = stamp
    return Trajectory(vehicle_id=vehicle_id, seq=seq, points=tuple(points))


def state_json(vehicle_id: str, state: LiveState, stamp_s: float, **detail) -> str:
    """The body the Zenoh side's live/state carries too: vehicle_id, state, stamp_s, the details."""
    return json.dumps(state_body(vehicle_id, state, stamp_s, **detail), default=str)


def string_cdr(text: str) -> bytes:
    return msgs.serialize(msgs.typestore().types[STRING](data=text), STRING)


# --- I/O ----------------------------------------------------------------------------------


class Ros2LiveInput:
    """The ROS 2 side of live input: subscriptions with MS tokens, the state publisher with its MP token.

    Constructing does no I/O; open(session) declares on a session the caller owns (close()
    leaves it open). Samples are decoded on zenoh's thread and handed to `sink` there.
    `domain_id` None: $ROS_DOMAIN_ID, else 0, as the telemetry's ROS 2 topics."""

    def __init__(
        self,
        vehicle_id: str,
        sink: Callable[[object], object],
        *,
        domain_id: int | None = None,
        qos: str | None = None,
        node_id: int = NODE_ID,
        clock=time.time,
    ):
        self.namespace = rz.check_name(f"/{vehicle_id}", "--vehicle-id (the ROS 2 namespace)")
        self.vehicle_id = vehicle_id
        self.domain_id = rz.check_domain_id(domain_id_from_env() if domain_id is None else domain_id)
        self.qos = qos or rz.qos_keyexpr()
        self.node_id = int(node_id)
        self._sink = sink
        self._clock = clock
        self._session = None
        self._declared: list = []
        self._state_pub: rz.Ros2Publisher | None = None
        self._lock = threading.Lock()
        self.zid = ""
        self.received: Counter = Counter()  # per topic, every sample (its count is the seq)
        self.refused: Counter = Counter()  # per refusal kind
        self.last_refusal: Refusal | None = None
        self.dropped = 0  # items the sink said it could not take (returned False)
        self.sink_errors = 0  # items the sink raised on
        msgs.typestore()  # fail here, with the install hint
        # rosbags builds its (de)serialisers on first use: here, not on zenoh's thread
        string_cdr("")
        goal_from_cdr(msgs.serialize(msgs.pose_stamped(0, (0.0,) * 4), msgs.POSE_STAMPED), vehicle_id, 0)
        trajectory_from_cdr(msgs.serialize(msgs.path(0, [(0.0,) * 4] * 2), msgs.PATH), vehicle_id, 0)

    # names -----------------------------------------------------------------------------

    def topic(self, name: str) -> str:
        return f"{self.namespace}/{name}"

    def keyexpr(self, name: str, msgtype: str) -> str:
        return rz.topic_keyexpr(self.domain_id, self.topic(name), msgtype, msgs.type_hash(msgtype))

    @property
    def node_token(self) -> str:
        return rz.node_token(self.domain_id, self.zid, self.node_id, self.namespace, NODE_NAME)

    def entity_token(self, eid: int, kind: str, name: str, msgtype: str) -> str:
        return rz.entity_token(
            self.domain_id,
            self.zid,
            self.node_id,
            eid,
            kind,
            self.namespace,
            NODE_NAME,
            self.topic(name),
            msgtype,
            msgs.type_hash(msgtype),
            self.qos,
        )

    # lifecycle -------------------------------------------------------------------------

    def open(self, session) -> Ros2LiveInput:
        import zenoh

        self._session = session
        self.zid = str(session.zid())
        lv = session.liveliness()
        self._declared.append(lv.declare_token(self.node_token))
        eid = FIRST_ENTITY_ID
        for name, msgtype in SUBSCRIBED.items():
            # the whole topic, so another type or distribution's hash is refused with a reason, not ignored
            prefix = f"{self.domain_id}/{self.topic(name).strip('/')}"
            self._declared.append(session.declare_subscriber(f"{prefix}/**", self._callback(name)))
            self._declared.append(lv.declare_token(self.entity_token(eid, rz.SUBSCRIPTION, name, msgtype)))
            eid += 1
        key = self.keyexpr(STATE_TOPIC, STRING)
        token_key = self.entity_token(eid, rz.PUBLISHER, STATE_TOPIC, STRING)
        zpub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
        self._state_pub = rz.Ros2Publisher(
            zpub, lv.declare_token(token_key), key, token_key, STRING, self.topic(STATE_TOPIC)
        )
        return self

    def close(self) -> None:
        if self._state_pub is not None:
            self._state_pub.undeclare()
            self._state_pub = None
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:
                pass
        self._declared = []
        self._session = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # traffic ---------------------------------------------------------------------------

    def _callback(self, name: str):
        def on_sample(sample) -> None:
            try:
                self.handle(name, str(sample.key_expr), sample.payload.to_bytes())
            except Exception as exc:  # the sink's own failure: count it, never kill zenoh's thread
                with self._lock:
                    self.sink_errors += 1
                log.warning("ROS 2 %s: the sink failed: %r", self.topic(name), exc)

        return on_sample

    def handle(self, name: str, key: str, cdr: bytes) -> None:
        """One sample on topic `name` (arrived on `key`) -> a command or a refusal to the sink."""
        msgtype = SUBSCRIBED[name]
        prefix = f"{self.domain_id}/{self.topic(name).strip('/')}/"
        if not key.startswith(prefix) or key[len(prefix) :].count("/") != 1:
            return  # a deeper topic (/<id>/goal_pose/x) is not this one
        with self._lock:
            self.received[name] += 1
            seq = self.received[name]
        expected = self.keyexpr(name, msgtype)
        if key != expected:
            got = key.split("/")[-2:]
            self._refuse(
                Refusal(
                    "malformed",
                    f"{self.topic(name)}: type {'/'.join(got)} is not {msgtype} with Jazzy's hash "
                    f"{msgs.type_hash(msgtype)} (rmw_zenoh key {key!r})",
                )
            )
            return
        convert = goal_from_cdr if name == GOAL_TOPIC else trajectory_from_cdr
        out = convert(cdr, self.vehicle_id, seq)
        if isinstance(out, Refusal):
            self._refuse(Refusal(out.kind, f"{self.topic(name)}: {out.reason}"))
            return
        self._deliver(out)

    def _deliver(self, item) -> None:
        if self._sink(item) is False:  # the inbox's push: its queue was full
            with self._lock:
                self.dropped += 1

    def _refuse(self, refusal: Refusal) -> None:
        with self._lock:
            self.refused[refusal.kind] += 1
            self.last_refusal = refusal
        log.warning("ROS 2 input refused (%s): %s", refusal.kind, refusal.reason)
        self._deliver(refusal)

    def publish_state(self, state: LiveState, **detail) -> None:
        """The live state on /<id>/live_state as JSON in a std_msgs/String: no standard ROS type
        carries a navigation state with its detail, and JSON reads the same in `ros2 topic echo`
        as in any script."""
        if self._state_pub is None:
            return
        stamp_s = float(self._clock())
        try:
            self._state_pub.put(string_cdr(state_json(self.vehicle_id, state, stamp_s, **detail)), int(stamp_s * 1e9))
        except Exception as exc:  # a closed session must not stop the flight
            log.warning("ROS 2 live_state: publish failed: %s", exc)
