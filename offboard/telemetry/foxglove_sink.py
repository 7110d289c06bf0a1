"""FoxgloveSink: a live Foxglove WebSocket (foxglove-sdk) fed by every control step.

Open Foxglove -> "Open connection" -> Foxglove WebSocket -> ws://HOST:PORT. Channels:

    /tf                       foxglove.FrameTransform   odom -> base_link (the vehicle in the 3D panel)
    /<id>/pose                foxglove.PoseInFrame      measured pose, frame odom
    /<id>/reference/pose      foxglove.PoseInFrame      eta_d(t), frame odom
    /<id>/reference/path      foxglove.PosesInFrame     eta_d over the whole flight, frame odom (1 Hz)
    /<id>/path                foxglove.PosesInFrame     the flown path, last 60 s at 10 Hz (1 Hz)
    /<id>/state, /command, /estimate/observer, /estimate/adaptive, /timing, /status
                              JSON with the JSON Schemas of offboard.telemetry.schema (Plot panel)

Frames are the ROS ones (REP 103/105, flightspec/ros2/messages.py): odom is ENU, base_link FLU
turned by the heading only. The well-known schemas travel protobuf-encoded, as the SDK does.
Same queue and thread as the other sinks: the loop never waits on a browser.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

from flightspec.ros2.messages import BASE_FRAME, ODOM_FRAME, quaternion_from_yaw
from offboard.telemetry import schema
from offboard.telemetry.ros2_sink import SLOW_EVERY_S, TRAIL_EVERY_STEPS, TRAIL_MAX_POSES, reference_path
from offboard.telemetry.sink import StepSample
from offboard.telemetry.threaded import ThreadedSink

DEFAULT_PORT = 8765
JSON_TOPICS = ("state", "command", "estimate/observer", "estimate/adaptive", "timing", "status")


class FoxgloveUnavailable(RuntimeError):
    """foxglove-sdk is not installed."""


def _sdk():
    try:
        import foxglove
        from foxglove import channels, messages
    except ImportError:
        raise FoxgloveUnavailable(
            "--foxglove needs the foxglove extra: pip install 'offboard-nmpc[foxglove]'"
        ) from None
    return foxglove, channels, messages


class FoxgloveSink(ThreadedSink):
    """Constructing does no I/O; open() starts the server (port 0: any free port, see .port)."""

    transport = "foxglove"

    def __init__(
        self,
        vehicle_id: str,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        *,
        reference=None,
        duration_s: float = 0.0,
        rate_hz: float = 30.0,
        queue_size: int = 64,
        wall_clock: Callable[[], float] = time.time,
    ):
        super().__init__(schema.check_vehicle_id(vehicle_id), queue_size)
        _sdk()
        if not 0 <= int(port) < 65536:
            raise ValueError(f"--foxglove port {port}: must be 0-65535")
        self.vehicle_id = vehicle_id
        self.host, self.requested_port = host, int(port)
        self._clock = wall_clock
        self._path = reference_path(reference, duration_s) if reference is not None and duration_s > 0 else None
        self._slow_every = max(1, int(round(SLOW_EVERY_S * rate_hz)))
        self._sent = 0
        self._path_poses = None
        self._trail: list = []
        self._server = None
        self._ch: dict[str, object] = {}
        self._ctx = None

    @property
    def port(self) -> int | None:
        return self._server.port if self._server is not None else None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _start(self) -> None:
        foxglove, channels, _ = _sdk()
        self._ctx = ctx = foxglove.Context()  # channels close when their context is collected
        vid = self.vehicle_id
        self._ch = {
            "tf": channels.FrameTransformChannel("/tf", context=ctx),
            "pose": channels.PoseInFrameChannel(f"/{vid}/pose", context=ctx),
            "reference/pose": channels.PoseInFrameChannel(f"/{vid}/reference/pose", context=ctx),
            "path": channels.PosesInFrameChannel(f"/{vid}/path", context=ctx),
        }
        if self._path is not None:
            self._ch["reference/path"] = channels.PosesInFrameChannel(f"/{vid}/reference/path", context=ctx)
        for topic in JSON_TOPICS:
            body = schema.json_schema("controller", topic)
            self._ch[topic] = foxglove.Channel(
                f"/{vid}/{topic}",
                message_encoding="json",
                context=ctx,
                schema=foxglove.Schema(name=body["title"], encoding="jsonschema", data=json.dumps(body).encode()),
            )
        self._server = foxglove.start_server(
            name=f"offboard {vid}", host=self.host, port=self.requested_port, context=ctx
        )

    def _ready(self) -> bool:
        return self._server is not None

    def _stop_transport(self) -> None:
        if self._server is not None:
            try:
                self._server.stop()
            except Exception:
                pass
            self._server = None
        for ch in self._ch.values():
            try:
                ch.close()
            except Exception:
                pass
        self._ch = {}
        self._ctx = None

    def _emit(self, sample: StepSample) -> None:
        _, _, m = _sdk()
        stamp = self._clock()
        sec = int(stamp)
        ts = m.Timestamp(sec=sec, nsec=int((stamp - sec) * 1e9))
        eta = sample.eta
        if all(math.isfinite(v) for v in eta):
            self._ch["tf"].log(
                m.FrameTransform(
                    timestamp=ts,
                    parent_frame_id=ODOM_FRAME,
                    child_frame_id=BASE_FRAME,
                    translation=m.Vector3(x=eta[0], y=eta[1], z=eta[2]),
                    rotation=_quaternion(m, eta[3]),
                )
            )
            self._ch["pose"].log(m.PoseInFrame(timestamp=ts, frame_id=ODOM_FRAME, pose=_pose(m, eta)))
            if self._sent % TRAIL_EVERY_STEPS == 0:
                self._trail.append(_pose(m, eta))
                del self._trail[:-TRAIL_MAX_POSES]
        if self._trail and self._sent % self._slow_every == 0:
            self._ch["path"].log(m.PosesInFrame(timestamp=ts, frame_id=ODOM_FRAME, poses=list(self._trail)))
        if all(math.isfinite(v) for v in sample.eta_ref):
            self._ch["reference/pose"].log(
                m.PoseInFrame(timestamp=ts, frame_id=ODOM_FRAME, pose=_pose(m, sample.eta_ref))
            )
        if self._path is not None and self._sent % self._slow_every == 0:
            if self._path_poses is None:  # built once: the reference does not change
                self._path_poses = [_pose(m, e) for e in self._path]
            self._ch["reference/path"].log(m.PosesInFrame(timestamp=ts, frame_id=ODOM_FRAME, poses=self._path_poses))
        self._sent += 1
        payloads = schema.encode_step(sample, stamp, self.counters())
        for topic in JSON_TOPICS:
            self._ch[topic].log(payloads[topic])


def _quaternion(m, psi):
    x, y, z, w = quaternion_from_yaw(psi)
    return m.Quaternion(x=x, y=y, z=z, w=w)


def _pose(m, eta):
    return m.Pose(
        position=m.Vector3(x=float(eta[0]), y=float(eta[1]), z=float(eta[2])), orientation=_quaternion(m, eta[3])
    )
