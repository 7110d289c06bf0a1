"""Standard ROS 2 messages built from the model's frames, serialised to CDR by `rosbags`.

REP 103 frames are the model's own: inertial ENU (x east, y north, z up) and body FLU
(x forward, y left, z up), so positions and velocities go across unchanged; the only
conversion is the heading psi (rad, CCW from east) into a quaternion about +z. REP 105
names: the pose is in `odom` (the autopilot's local, continuous frame, origin at home), the
body is `base_link`. The model has no roll or pitch, so `base_link` here is the yaw-rotated
frame the model's nu lives in (MAVLink's BODY_NED turned into FLU); twists and commands are
expressed in it.

Type hashes (RIHS01, REP 2011) are computed by rosbags from the message definitions of
ROS 2 Jazzy, the distribution rmw_zenoh ships with.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache

import numpy as np

ODOMETRY = "nav_msgs/msg/Odometry"
PATH = "nav_msgs/msg/Path"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TYPES = (ODOMETRY, PATH, POSE_STAMPED, TWIST_STAMPED, VECTOR3_STAMPED, TF_MESSAGE, DIAGNOSTIC_ARRAY)

MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"

# diagnostic_msgs/DiagnosticStatus levels
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3


class Ros2Unavailable(RuntimeError):
    """The `ros2` extra (rosbags) is not installed."""


@lru_cache(maxsize=1)
def typestore():
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise Ros2Unavailable("ROS 2 output needs the ros2 extra: pip install 'offboard-nmpc[ros2]'") from None
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def type_hash(msgtype: str) -> str:
    """RIHS01_<sha256 hex> of the type description (what rmw_zenoh puts in keys and tokens)."""
    return typestore().hash_rihs01(msgtype)


@cache
def msgdef(msgtype: str) -> str:
    """The concatenated .msg definition (MCAP schema encoding `ros2msg`)."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


def serialize(msg, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes, msgtype: str):
    return typestore().deserialize_cdr(data, msgtype)


def quaternion_from_yaw(psi_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by psi about +z (ENU up / FLU up)."""
    half = 0.5 * float(psi_rad)
    return 0.0, 0.0, math.sin(half), math.cos(half)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _t(name: str):
    return typestore().types[name]


def _finite(v) -> float:
    v = float(v)
    return v if math.isfinite(v) else math.nan


def header(stamp_ns: int, frame_id: str):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _t("std_msgs/msg/Header")(stamp=_t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec), frame_id=frame_id)


def _vector3(x, y, z):
    return _t("geometry_msgs/msg/Vector3")(x=_finite(x), y=_finite(y), z=_finite(z))


def _pose(eta):
    qx, qy, qz, qw = quaternion_from_yaw(eta[3])
    return _t("geometry_msgs/msg/Pose")(
        position=_t("geometry_msgs/msg/Point")(x=_finite(eta[0]), y=_finite(eta[1]), z=_finite(eta[2])),
        orientation=_t("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )


def _twist(v4):
    return _t("geometry_msgs/msg/Twist")(linear=_vector3(v4[0], v4[1], v4[2]), angular=_vector3(0.0, 0.0, v4[3]))


def odometry(stamp_ns: int, eta, nu, frame_id: str = ODOM_FRAME, child_frame_id: str = BASE_FRAME):
    """eta [x, y, z ENU m, psi rad] -> pose in frame_id; nu [u_l, u_m, u_n m/s, omega rad/s] FLU ->
    twist in child_frame_id. Covariances are zero: not estimated here."""
    zeros = np.zeros(36)
    return _t(ODOMETRY)(
        header=header(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=_pose(eta), covariance=zeros),
        twist=_t("geometry_msgs/msg/TwistWithCovariance")(twist=_twist(nu), covariance=zeros.copy()),
    )


def pose_stamped(stamp_ns: int, eta, frame_id: str = ODOM_FRAME):
    return _t(POSE_STAMPED)(header=header(stamp_ns, frame_id), pose=_pose(eta))


def path(stamp_ns: int, etas, frame_id: str = ODOM_FRAME, stamps_ns=None):
    """A nav_msgs/Path through rows of eta; stamps_ns (optional) stamps each pose."""
    stamps = stamps_ns if stamps_ns is not None else [stamp_ns] * len(etas)
    return _t(PATH)(
        header=header(stamp_ns, frame_id), poses=[pose_stamped(int(s), e, frame_id) for s, e in zip(stamps, etas)]
    )


def twist_stamped(stamp_ns: int, v4, frame_id: str = BASE_FRAME):
    """[vx, vy, vz m/s, yaw rate rad/s] in frame_id (command units for commands and disturbances)."""
    return _t(TWIST_STAMPED)(header=header(stamp_ns, frame_id), twist=_twist(v4))


def vector3_stamped(stamp_ns: int, xyz, frame_id: str = ""):
    return _t(VECTOR3_STAMPED)(header=header(stamp_ns, frame_id), vector=_vector3(*xyz))


def tf_message(stamp_ns: int, eta, parent: str = ODOM_FRAME, child: str = BASE_FRAME):
    qx, qy, qz, qw = quaternion_from_yaw(eta[3])
    tf = _t("geometry_msgs/msg/TransformStamped")(
        header=header(stamp_ns, parent),
        child_frame_id=child,
        transform=_t("geometry_msgs/msg/Transform")(
            translation=_vector3(eta[0], eta[1], eta[2]),
            rotation=_t("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
        ),
    )
    return _t(TF_MESSAGE)(transforms=[tf])


def diagnostic_array(stamp_ns: int, name: str, level: int, message: str, values: dict, hardware_id: str = ""):
    kv = _t("diagnostic_msgs/msg/KeyValue")
    status = _t("diagnostic_msgs/msg/DiagnosticStatus")(
        level=int(level),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[kv(key=str(k), value=str(v)) for k, v in values.items()],
    )
    return _t(DIAGNOSTIC_ARRAY)(header=header(stamp_ns, ""), status=[status])
