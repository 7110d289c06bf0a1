"""Ros2Sink: each control step as standard ROS 2 messages over Zenoh, the way rmw_zenoh carries them.

A ROS 2 machine with `RMW_IMPLEMENTATION=rmw_zenoh_cpp` sees a node `/<id>/offboard` and
these topics (`ros2 topic list`, `ros2 topic echo /v0/odom`); no ROS install is needed here.

    /<id>/odom                nav_msgs/Odometry          measured state: pose in odom (ENU), twist in base_link (FLU)
    /<id>/reference/pose      geometry_msgs/PoseStamped  eta_d(t), odom
    /<id>/reference/path      nav_msgs/Path              eta_d over the whole flight, odom (1 Hz)
    /<id>/path                nav_msgs/Path              the flown path, last 60 s at 10 Hz, odom (1 Hz)
    /<id>/cmd_vel             geometry_msgs/TwistStamped command sent mu, base_link (m/s, rad/s about z)
    /<id>/estimate/observer   geometry_msgs/TwistStamped momentum observer d_hat, base_link, command units
    /<id>/estimate/adaptive   geometry_msgs/TwistStamped adaptive law d_hat, base_link, command units
    /<id>/solver/timing       geometry_msgs/Vector3Stamped x solve_ms, y compute_ms, z loop_ms
    /diagnostics              diagnostic_msgs/DiagnosticArray  controller, solver status, fallback, link (1 Hz)
    /tf                       tf2_msgs/TFMessage         odom -> base_link

Same queue and thread as ZenohSink (publish() never waits); only the declarations and the
encoding differ. Wire conventions: flightspec/ros2/rmw_zenoh.py; frames: flightspec/ros2/messages.py.
"""

from __future__ import annotations

import math
import os

import numpy as np

from flightspec.ros2 import messages as msgs
from flightspec.ros2.rmw_zenoh import Ros2Node, check_domain_id, check_name
from offboard.telemetry import schema
from offboard.telemetry.sink import StepSample
from offboard.telemetry.zenoh_sink import ZenohSink

NODE_NAME = "offboard"
SLOW_EVERY_S = 1.0  # path and diagnostics
PATH_MAX_POSES = 400
TRAIL_EVERY_STEPS = 3  # the flown path: one pose every 3 steps (10 Hz at 30 Hz) ...
TRAIL_MAX_POSES = 600  # ... over the last 60 s

# relative names resolve under the node's namespace /<id>
TOPICS = {
    "odom": msgs.ODOMETRY,
    "reference/pose": msgs.POSE_STAMPED,
    "reference/path": msgs.PATH,
    "path": msgs.PATH,
    "cmd_vel": msgs.TWIST_STAMPED,
    "estimate/observer": msgs.TWIST_STAMPED,
    "estimate/adaptive": msgs.TWIST_STAMPED,
    "solver/timing": msgs.VECTOR3_STAMPED,
    "/diagnostics": msgs.DIAGNOSTIC_ARRAY,
    "/tf": msgs.TF_MESSAGE,
}
TRUTH_BASE_FRAME = "truth/base_link"  # as sitl_plant/ros2.py (duplicated on purpose)


def _v(values) -> list[float]:
    """JSON numbers back to floats (null -> NaN)."""
    return [math.nan if x is None else float(x) for x in values]


def step_messages(topic: str, payload: dict, stamp_ns: int) -> list[tuple[str, str, object]]:
    """One JSON telemetry topic (offboard.telemetry.schema) -> [(ROS topic, type, message)].

    The one mapping from our telemetry to ROS 2 messages: the live Ros2Sink and the MCAP
    recorder both use it; ROS topics are relative to /<vehicle_id> unless they start with '/'."""
    if topic == "state":
        eta, nu = _v(payload["eta"]), _v(payload["nu"])
        out = [("odom", msgs.ODOMETRY, msgs.odometry(stamp_ns, eta, nu))]
        if all(math.isfinite(v) for v in eta):
            out.append(("/tf", msgs.TF_MESSAGE, msgs.tf_message(stamp_ns, eta)))
        return out
    if topic == "reference":
        return [("reference/pose", msgs.POSE_STAMPED, msgs.pose_stamped(stamp_ns, _v(payload["eta_ref"])))]
    if topic == "command":
        return [("cmd_vel", msgs.TWIST_STAMPED, msgs.twist_stamped(stamp_ns, _v(payload["mu"])))]
    if topic in ("estimate/observer", "estimate/adaptive"):
        return [(topic, msgs.TWIST_STAMPED, msgs.twist_stamped(stamp_ns, _v(payload["d_hat"])))]
    if topic == "timing":
        ms = _v([payload["solve_ms"], payload["compute_ms"], payload["loop_ms"]])
        return [("solver/timing", msgs.VECTOR3_STAMPED, msgs.vector3_stamped(stamp_ns, ms))]
    return []


def truth_messages(topic: str, payload: dict, stamp_ns: int) -> list[tuple[str, str, object]]:
    """The plant's JSON truth -> ROS 2 messages, as `sitl-plant --ros2` publishes them."""
    if topic == "state":
        return [
            (
                "truth/odom",
                msgs.ODOMETRY,
                msgs.odometry(stamp_ns, _v(payload["eta"]), _v(payload["nu"]), child_frame_id=TRUTH_BASE_FRAME),
            )
        ]
    if topic == "disturbance":
        return [
            ("truth/disturbance", msgs.TWIST_STAMPED, msgs.twist_stamped(stamp_ns, _v(payload["d"]), TRUTH_BASE_FRAME))
        ]
    return []


_ZERO_SAMPLE = StepSample(
    vehicle_id="warmup",
    seq=0,
    t_s=0.0,
    eta=(0.0,) * 4,
    nu=(0.0,) * 4,
    eta_ref=(0.0,) * 4,
    mu=(0.0,) * 4,
    d_hat_observer=(0.0,) * 4,
    d_hat_adaptive=(0.0,) * 4,
    xi_hat=(),
    solve_ms=0.0,
    compute_ms=0.0,
    loop_ms=0.0,
    telemetry_age_ms=0.0,
    controller="",
    status="",
)


def domain_id_from_env(default: int = 0) -> int:
    text = os.environ.get("ROS_DOMAIN_ID", "")
    return int(text) if text.isdigit() else default


def reference_path(reference, duration_s: float, max_poses: int = PATH_MAX_POSES) -> np.ndarray:
    """eta_d sampled over [0, duration_s]: at most max_poses rows, at least every 0.1 s when that fits."""
    n = int(min(max_poses, max(2, duration_s / 0.1 + 1)))
    return np.asarray(reference.sample(np.linspace(0.0, duration_s, n)).eta)


def diagnostic_level(sample: StepSample) -> int:
    if not sample.ok:
        return msgs.DIAG_ERROR
    return msgs.DIAG_OK if sample.fallback == "none" else msgs.DIAG_WARN


class Ros2Sink(ZenohSink):
    """TelemetrySink publishing ROS 2 messages; open() declares the node, publishers and tokens."""

    transport = "ROS 2"

    def __init__(
        self,
        vehicle_id: str,
        options=None,
        *,
        domain_id: int | None = None,
        reference=None,
        duration_s: float = 0.0,
        rate_hz: float = 30.0,
        session=None,
        **kwargs,
    ):
        """`session`: an open zenoh session to share (it stays open at close); otherwise one
        is opened from `options` like ZenohSink's."""
        if session is not None:
            kwargs["session_factory"] = lambda: session
        super().__init__(vehicle_id, options, **kwargs)
        self._owns_session = session is None
        msgs.typestore()  # fail here, with the install hint, rather than on the thread
        self.domain_id = check_domain_id(domain_id_from_env() if domain_id is None else domain_id)
        self.namespace = check_name(f"/{vehicle_id}", "--vehicle-id (the ROS 2 namespace)")
        # the reference path is built once; each send only restamps its header
        self._path = (
            msgs.path(0, reference_path(reference, duration_s)) if reference is not None and duration_s > 0 else None
        )
        self._slow_every = max(1, int(round(SLOW_EVERY_S * rate_hz)))
        self._node: Ros2Node | None = None
        self._sent_slow = 0
        self._trail: list = []
        self.encode(_ZERO_SAMPLE, 0)  # rosbags builds its serialisers on first use: not mid-flight
        self._sent_slow = 0
        self._trail = []

    def _declare(self) -> None:
        self._node = Ros2Node(self._session, NODE_NAME, self.namespace, self.domain_id).open()
        for topic, msgtype in TOPICS.items():
            if topic == "reference/path" and self._path is None:
                continue
            self._publishers[topic] = self._node.publisher(topic, msgtype, msgs.type_hash(msgtype))

    def _close_session(self) -> None:
        if self._node is not None:
            self._node.close()
            self._node = None
        self._publishers = {}
        super()._close_session()

    @property
    def node(self) -> Ros2Node | None:
        return self._node

    def encode(self, sample: StepSample, stamp_ns: int) -> dict[str, bytes]:
        """ROS topic -> CDR bytes for one step (the 1 Hz topics only every SLOW_EVERY_S)."""
        out: dict[str, bytes] = {}
        for topic, payload in schema.encode_step(sample, stamp_ns / 1e9).items():
            for ros_topic, msgtype, msg in step_messages(topic, payload, stamp_ns):
                out[ros_topic] = msgs.serialize(msg, msgtype)
        if self._sent_slow % TRAIL_EVERY_STEPS == 0 and all(math.isfinite(v) for v in sample.eta):
            self._trail.append(msgs.pose_stamped(stamp_ns, sample.eta))
            del self._trail[:-TRAIL_MAX_POSES]
        if self._sent_slow % self._slow_every == 0:
            if self._trail:
                trail = type(self._path or msgs.path(0, []))(
                    header=msgs.header(stamp_ns, msgs.ODOM_FRAME), poses=list(self._trail)
                )
                out["path"] = msgs.serialize(trail, msgs.PATH)
            if self._path is not None:
                restamped = type(self._path)(header=msgs.header(stamp_ns, msgs.ODOM_FRAME), poses=self._path.poses)
                out["reference/path"] = msgs.serialize(restamped, msgs.PATH)
            values = {
                "controller": sample.controller,
                "status": sample.status,
                "fallback": sample.fallback,
                "link": sample.link,
                "iterations": sample.iterations,
                "solve_ms": f"{sample.solve_ms:.3f}",
                "t_s": f"{sample.t_s:.3f}",
                "seq": sample.seq,
            }
            out["/diagnostics"] = msgs.serialize(
                msgs.diagnostic_array(
                    stamp_ns,
                    f"{self.namespace}/{NODE_NAME}: controller",
                    diagnostic_level(sample),
                    sample.status,
                    values,
                    hardware_id=self.vehicle_id,
                ),
                msgs.DIAGNOSTIC_ARRAY,
            )
        self._sent_slow += 1
        return out

    def _emit(self, sample: StepSample) -> None:
        stamp_ns = int(self._clock() * 1e9)
        for topic, cdr in self.encode(sample, stamp_ns).items():
            self._publishers[topic].put(cdr, stamp_ns)
