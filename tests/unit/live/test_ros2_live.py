"""ROS 2 live input: CDR from rosbags decoded into Goal/Trajectory, the odom ENU -> local NED and
heading conversions both ways, refusals with their reasons, and the rmw_zenoh keys and
liveliness tokens (held against literal strings) on a fake session."""

import json
import math

import numpy as np
import pytest

from flightspec.ros2 import messages as msgs
from flightspec.ros2 import rmw_zenoh as rz
from offboard.frames import wrap_pi
from offboard.live import ros2 as lr
from offboard.live.commands import Goal, LiveState, Refusal, Trajectory
from tests.integration import ros2_publisher as pub

# Jazzy's RIHS01 values, as `ros2 topic info -v` and other independent implementations give them
POSE_STAMPED_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
PATH_HASH = "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ZID = "8b20917502ee955ac4476e0266340d5c"


def test_type_hashes_are_ros2s_own():
    assert msgs.type_hash(msgs.POSE_STAMPED) == POSE_STAMPED_HASH == pub.POSE_STAMPED_HASH
    assert msgs.type_hash(msgs.PATH) == PATH_HASH == pub.PATH_HASH
    assert msgs.type_hash(lr.STRING) == STRING_HASH


def test_goal_pose_cdr_round_trips_into_a_ned_goal():
    cdr = pub.goal_pose_cdr(3.0, -4.0, -2.5, 2.0, stamp_ns=123)
    goal = lr.goal_from_cdr(cdr, "v0", 7)
    assert isinstance(goal, Goal) and (goal.vehicle_id, goal.seq, goal.speed_m_s) == ("v0", 7, None)
    assert (goal.north_m, goal.east_m, goal.down_m) == pytest.approx((3.0, -4.0, -2.5), abs=1e-12)
    assert goal.yaw_ned_rad == pytest.approx(2.0, abs=1e-12)


def test_the_product_s_own_odom_pose_decodes_to_the_same_point():
    """The pose /<id>/reference/pose carries (ENU eta) comes back as the NED the loop flew."""
    eta_enu = (5.0, 2.0, 3.0, 0.3)  # x east, y north, z up, psi CCW from east
    goal = lr.goal_from_cdr(msgs.serialize(msgs.pose_stamped(0, eta_enu), msgs.POSE_STAMPED), "v0", 1)
    assert (goal.north_m, goal.east_m, goal.down_m) == pytest.approx((2.0, 5.0, -3.0))
    assert goal.yaw_ned_rad == pytest.approx(math.pi / 2 - 0.3)


def test_plan_cdr_round_trips_into_a_timed_trajectory():
    points = [(0.0, 0.0, 0.0, -2.0, 0.0), (1.5, 1.0, 0.5, -2.0, 0.5), (4.25, 2.0, 1.0, -3.0, -3.0)]
    traj = lr.trajectory_from_cdr(pub.plan_cdr(points, start_ns=1_700_000_000_000_000_000), "v1", 3)
    assert isinstance(traj, Trajectory) and (traj.vehicle_id, traj.seq) == ("v1", 3)
    got = [(p.t_s, p.north_m, p.east_m, p.down_m, p.yaw_ned_rad) for p in traj.points]
    assert np.allclose(got, points, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, math.pi / 2, math.pi, -math.pi + 1e-6, 3.5, -7.0, 10.0])
def test_heading_ned_round_trips_through_the_odom_quaternion_wrapped(yaw):
    q = lr.quaternion_from_yaw_ned(yaw)
    assert math.isclose(sum(c * c for c in q), 1.0)
    back = lr.yaw_ned_from_quaternion(*q)
    assert abs(wrap_pi(back - yaw)) < 1e-12 and -math.pi < back <= math.pi


def test_enu_conventions_by_hand():
    # facing east in odom (identity quaternion) is heading 90 deg NED; facing north is 0
    assert lr.yaw_ned_from_quaternion(0, 0, 0, 1) == pytest.approx(math.pi / 2)
    s = math.sqrt(0.5)
    assert lr.yaw_ned_from_quaternion(0, 0, s, s) == pytest.approx(0.0, abs=1e-12)
    assert lr.yaw_ned_from_quaternion(0, 0, 2 * s, 2 * s) == pytest.approx(0.0, abs=1e-12)  # not unit: normalised
    assert lr.yaw_ned_from_quaternion(0, 0, 0, 0) is None  # no heading asked
    assert lr.ned_from_enu_point(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)


@pytest.mark.parametrize(
    "cdr, words",
    [
        (b"", "encapsulation"),
        (b"\x00\x01\x00\x00garbage", "not a geometry_msgs/msg/PoseStamped"),
        (pub.goal_pose_cdr(1, 2, -3, 0)[:40], "PoseStamped"),
        (pub.plan_cdr([(0, 0, 0, -1, 0), (1, 1, 0, -1, 0)]), "PoseStamped"),  # another type's bytes
    ],
)
def test_bad_cdr_is_refused_as_malformed(cdr, words):
    out = lr.goal_from_cdr(cdr, "v0", 1)
    assert isinstance(out, Refusal) and out.kind == "malformed" and words in out.reason


@pytest.mark.parametrize("frame", ["map", "", "base_link"])
def test_a_goal_outside_odom_is_refused_with_the_frame(frame):
    out = lr.goal_from_cdr(pub.goal_pose_cdr(1, 2, -3, 0, frame_id=frame), "v0", 1)
    assert out.kind == "malformed" and repr(frame) in out.reason and "'odom'" in out.reason


def test_plan_refusals_name_the_fault():
    ok = [(0, 0, 0, -1, 0), (1, 1, 0, -1, 0)]
    assert "frame_id 'map'" in lr.trajectory_from_cdr(pub.plan_cdr(ok, frame_id="map"), "v0", 1).reason
    same = lr.trajectory_from_cdr(pub.plan_cdr([(0, 0, 0, -1, 0), (0, 1, 0, -1, 0)]), "v0", 1)
    assert same.kind == "malformed" and "pose 1" in same.reason and "must increase" in same.reason
    back = lr.trajectory_from_cdr(pub.plan_cdr([(0, 0, 0, -1, 0), (2, 1, 0, -1, 0), (1, 2, 0, -1, 0)]), "v0", 1)
    assert "pose 2" in back.reason
    assert "1 poses: a trajectory takes 2 to 20000" in lr.trajectory_from_cdr(pub.plan_cdr(ok[:1]), "v0", 1).reason
    assert "at most" in lr.goal_from_cdr(bytes(lr.MAX_CDR_BYTES + 1), "v0", 1).reason
    nan = lr.trajectory_from_cdr(pub.plan_cdr([ok[0], (1, math.nan, 0, -1, 0)]), "v0", 1)
    assert nan.kind == "non_finite" and "pose 1" in nan.reason
    assert lr.goal_from_cdr(pub.goal_pose_cdr(math.inf, 0, -1, 0), "v0", 1).kind == "non_finite"


class _Declared:
    def __init__(self, log, what, key, callback=None):
        self.log, self.what, self.key, self.callback = log, what, key, callback
        self.puts: list = []
        log.append(("declare", what, key))

    def put(self, payload, attachment=None):
        self.puts.append((bytes(payload), bytes(attachment)))

    def undeclare(self):
        self.log.append(("undeclare", self.what, self.key))


class FakeSession:
    def __init__(self):
        self.log: list = []
        self.subs: dict = {}
        self.pubs: dict = {}

    def zid(self):
        return ZID

    def liveliness(self):
        return self

    def declare_token(self, key):
        return _Declared(self.log, "token", key)

    def declare_subscriber(self, key, callback):
        self.subs[key] = _Declared(self.log, "sub", key, callback)
        return self.subs[key]

    def declare_publisher(self, key, **kwargs):
        self.pubs[key] = _Declared(self.log, "pub", key)
        return self.pubs[key]


class FakeSample:
    def __init__(self, key, cdr):
        self.key_expr, self.payload = key, self

        self._cdr = cdr

    def to_bytes(self):
        return self._cdr


def test_keys_and_tokens_are_rmw_zenoh_s_for_a_subscriber_and_a_publisher():
    session, got = FakeSession(), []
    live = lr.Ros2LiveInput("v3", got.append, domain_id=2)
    assert session.log == []  # no I/O before open
    live.open(session)
    tokens = [k for op, what, k in session.log if what == "token"]
    qos = "::,10:,:,:,,"
    assert tokens == [
        f"@ros2_lv/2/{ZID}/1/1/NN/%/%v3/offboard_live",
        f"@ros2_lv/2/{ZID}/1/100/MS/%/%v3/offboard_live/%v3%goal_pose/geometry_msgs::msg::dds_::PoseStamped_/"
        f"{POSE_STAMPED_HASH}/{qos}",
        f"@ros2_lv/2/{ZID}/1/101/MS/%/%v3/offboard_live/%v3%plan/nav_msgs::msg::dds_::Path_/{PATH_HASH}/{qos}",
        f"@ros2_lv/2/{ZID}/1/102/MP/%/%v3/offboard_live/%v3%live_state/std_msgs::msg::dds_::String_/"
        f"{STRING_HASH}/{qos}",
    ]
    assert sorted(session.subs) == ["2/v3/goal_pose/**", "2/v3/plan/**"]
    assert list(session.pubs) == [f"2/v3/live_state/std_msgs::msg::dds_::String_/{STRING_HASH}"]
    assert live.keyexpr("goal_pose", msgs.POSE_STAMPED) == pub.goal_pose_key("v3", 2)
    assert live.keyexpr("plan", msgs.PATH) == pub.plan_key("v3", 2)
    live.close()
    assert sum(op == "undeclare" for op, _, _ in session.log) == 4 + 3  # tokens, subscribers, publisher


def test_samples_reach_the_sink_numbered_per_topic_and_bad_ones_are_counted():
    session, got = FakeSession(), []
    live = lr.Ros2LiveInput("v0", got.append, domain_id=0).open(session)
    on_goal, on_plan = session.subs["0/v0/goal_pose/**"].callback, session.subs["0/v0/plan/**"].callback
    on_goal(FakeSample(pub.goal_pose_key("v0"), pub.goal_pose_cdr(1, 2, -3, 0.5)))
    on_goal(FakeSample(pub.goal_pose_key("v0"), b"\x00\x01\x00\x00bad"))
    on_goal(FakeSample(pub.goal_pose_key("v0"), pub.goal_pose_cdr(4, 5, -6, 0.5)))
    on_plan(FakeSample(pub.plan_key("v0"), pub.plan_cdr([(0, 0, 0, -1, 0), (1, 1, 0, -1, 0)])))
    humble = "0/v0/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/TypeHashNotSupported"
    on_goal(FakeSample(humble, pub.goal_pose_cdr(1, 2, -3, 0.5)))
    on_goal(FakeSample("0/v0/goal_pose/deeper/geometry_msgs::msg::dds_::PoseStamped_/X", b""))  # not ours
    kinds = [type(x).__name__ for x in got]
    assert kinds == ["Goal", "Refusal", "Goal", "Trajectory", "Refusal"]
    assert [got[0].seq, got[2].seq, got[3].seq] == [1, 3, 1] and got[2].north_m == 4.0
    assert "/v0/goal_pose: not a geometry_msgs/msg/PoseStamped" in got[1].reason
    assert "TypeHashNotSupported" in got[4].reason and POSE_STAMPED_HASH in got[4].reason
    assert live.received == {"goal_pose": 4, "plan": 1} and live.refused == {"malformed": 2}


def test_a_full_sink_is_counted_as_dropped():
    session = FakeSession()
    live = lr.Ros2LiveInput("v0", lambda cmd: False, domain_id=0).open(session)
    session.subs["0/v0/goal_pose/**"].callback(FakeSample(pub.goal_pose_key("v0"), pub.goal_pose_cdr(1, 2, -3, 0)))
    assert live.dropped == 1 and live.refused == {}


def test_a_failing_sink_is_counted_not_raised_into_zenoh():
    session = FakeSession()

    def sink(cmd):
        raise RuntimeError("inbox full")

    live = lr.Ros2LiveInput("v0", sink, domain_id=0).open(session)
    session.subs["0/v0/goal_pose/**"].callback(FakeSample(pub.goal_pose_key("v0"), pub.goal_pose_cdr(1, 2, -3, 0)))
    assert live.sink_errors == 1 and live.refused == {}


def test_state_is_json_in_a_std_msgs_string_with_an_rmw_zenoh_attachment():
    session = FakeSession()
    live = lr.Ros2LiveInput("v0", lambda c: None, domain_id=0, clock=lambda: 12.5)
    live.publish_state(LiveState.MOVING)  # before open: nothing, no error
    live.open(session)
    live.publish_state(LiveState.ARRIVED, goal_seq=4, distance_m=0.12, target_ned_m=np.array([1.0, math.nan, -2.0]))
    ((payload, attachment),) = session.pubs[f"0/v0/live_state/std_msgs::msg::dds_::String_/{STRING_HASH}"].puts
    body = json.loads(msgs.deserialize(payload, lr.STRING).data)
    assert body == {
        "vehicle_id": "v0",
        "state": "arrived",
        "stamp_s": 12.5,
        "goal_seq": 4,
        "distance_m": 0.12,
        "target_ned_m": [1.0, None, -2.0],
    }
    a = rz.decode_attachment(attachment)
    token = [k for _, what, k in session.log if what == "token" and "/MP/" in k][0]
    assert (a.sequence_number, a.source_timestamp_ns, a.gid) == (1, 12_500_000_000, rz.gid_of(token))


def test_the_domain_comes_from_ros_domain_id_as_the_telemetry_s(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert lr.Ros2LiveInput("v0", print).keyexpr("plan", msgs.PATH) == pub.plan_key("v0", 7)
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert lr.Ros2LiveInput("v0", print).domain_id == 0
    with pytest.raises(rz.Ros2NameError):
        lr.Ros2LiveInput("v-0", print)  # not a ROS name token
