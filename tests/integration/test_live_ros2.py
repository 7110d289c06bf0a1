"""ROS 2 live input over real zenoh: an independent sender session (tests/integration/ros2_publisher.py,
rosbags and the rmw_zenoh conventions, none of the code under test) publishes goal_pose and plan
on the rmw_zenoh keys with Jazzy's hashes; a Ros2LiveInput on its own session, connected over
loopback TCP, hands the right Goal and Trajectory to its sink, refuses bad CDR, and its tokens
and live_state are what a ROS 2 graph would read."""

from __future__ import annotations

import json
import math
import queue
import time

import numpy as np
import pytest

from flightspec.ros2 import messages as msgs
from flightspec.ros2 import rmw_zenoh as rz
from offboard.live.commands import Goal, LiveState, Refusal, Trajectory
from offboard.live.ros2 import Ros2LiveInput
from offboard.telemetry.session import ZenohOptions, open_session
from tests.conftest import wait_for
from tests.integration import ros2_publisher as pub
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = pytest.mark.integration  # two zenoh sessions on loopback, no flight: a few seconds
ARRIVAL_S = 5.0
MEDIAN_LATENCY_MS = 5.0  # encode, put, route over loopback, decode, sink: well under a control period


@pytest.fixture
def link():
    """(sender session, live input, its sink's queue, the sender's liveliness events)."""
    ep = endpoint(free_tcp_port())
    sender = open_session(ZenohOptions(listen=(ep,)))
    events: list[tuple[str, str]] = []
    lv = sender.liveliness().declare_subscriber(
        "@ros2_lv/0/**", lambda s: events.append((str(s.kind), str(s.key_expr)))
    )
    receiver = open_session(ZenohOptions(connect=(ep,)))
    inbox: queue.Queue = queue.Queue()
    live = Ros2LiveInput("v0", inbox.put, domain_id=0).open(receiver)
    try:
        assert pub.wait_for_subscriber(sender, "v0", "goal_pose") and pub.wait_for_subscriber(sender, "v0", "plan")
        yield sender, live, inbox, events
    finally:
        live.close()
        lv.undeclare()
        receiver.close()
        sender.close()


def test_a_goal_pose_arrives_as_the_ned_goal(link):
    sender, _, inbox, _ = link
    pub.publish_goal_pose(sender, "v0", 12.0, -3.5, -8.0, -2.5)
    goal = inbox.get(timeout=ARRIVAL_S)
    assert isinstance(goal, Goal) and (goal.vehicle_id, goal.seq) == ("v0", 1)
    assert (goal.north_m, goal.east_m, goal.down_m) == pytest.approx((12.0, -3.5, -8.0), abs=1e-9)
    assert goal.yaw_ned_rad == pytest.approx(-2.5, abs=1e-9)
    latency_ms = []
    for seq in range(2, 22):
        t0 = time.perf_counter()
        pub.publish_goal_pose(sender, "v0", 1.0, 2.0, -3.0, math.pi, seq=seq)
        last = inbox.get(timeout=ARRIVAL_S)
        latency_ms.append((time.perf_counter() - t0) * 1e3)
    assert last.seq == 21 and abs(abs(last.yaw_ned_rad) - math.pi) < 1e-9
    assert float(np.median(latency_ms)) < MEDIAN_LATENCY_MS, latency_ms


def test_a_plan_arrives_as_the_timed_trajectory(link):
    sender, _, inbox, _ = link
    points = [(0.0, 0.0, 0.0, -5.0, 0.0), (2.0, 4.0, 0.0, -5.0, 0.0), (4.5, 4.0, 4.0, -6.0, 1.57)]
    pub.publish_plan(sender, "v0", points)
    traj = inbox.get(timeout=ARRIVAL_S)
    assert isinstance(traj, Trajectory) and (traj.vehicle_id, traj.seq) == ("v0", 1)
    got = [(p.t_s, p.north_m, p.east_m, p.down_m, p.yaw_ned_rad) for p in traj.points]
    assert np.allclose(got, points, atol=1e-9)


def test_bad_cdr_and_another_type_are_refused_and_counted(link):
    sender, live, inbox, _ = link
    sender.put(pub.goal_pose_key("v0"), b"\x00\x01\x00\x00not a pose")
    twist = msgs.serialize(msgs.twist_stamped(0, (1, 2, 3, 4)), msgs.TWIST_STAMPED)
    sender.put(f"0/v0/goal_pose/geometry_msgs::msg::dds_::TwistStamped_/{msgs.type_hash(msgs.TWIST_STAMPED)}", twist)
    pub.publish_goal_pose(sender, "v0", 1.0, 1.0, -2.0, 0.0)  # still served after both
    got = [inbox.get(timeout=ARRIVAL_S) for _ in range(3)]
    assert [type(x) for x in got] == [Refusal, Refusal, Goal]
    assert "not a geometry_msgs/msg/PoseStamped" in got[0].reason and "TwistStamped" in got[1].reason
    assert live.refused == {"malformed": 2} and got[2].seq == 3


def test_tokens_list_us_as_a_ros2_graph_would_and_state_is_published(link):
    sender, live, _, events = link
    puts = [k for kind, k in events if "PUT" in kind]
    zid = live.zid
    assert f"@ros2_lv/0/{zid}/1/1/NN/%/%v0/offboard_live" in puts
    subs = [k.split("/") for k in puts if "/MS/" in k]
    assert sorted(s[9] for s in subs) == ["%v0%goal_pose", "%v0%plan"]
    goal_sub = next(s for s in subs if s[9] == "%v0%goal_pose")
    assert goal_sub[10:12] == ["geometry_msgs::msg::dds_::PoseStamped_", pub.POSE_STAMPED_HASH]
    state_key = [k for k in puts if "/MP/" in k and "%live_state/" in k]
    assert len(state_key) == 1
    data: list = []
    sub = sender.declare_subscriber(
        "0/v0/live_state/**", lambda s: data.append((str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes()))
    )
    assert wait_for(lambda: (live.publish_state(LiveState.HOLDING, reason="timeout"), data)[1], ARRIVAL_S)
    key, payload, attachment = data[0]
    assert key == f"0/v0/live_state/std_msgs::msg::dds_::String_/{msgs.type_hash('std_msgs/msg/String')}"
    body = json.loads(msgs.deserialize(payload, "std_msgs/msg/String").data)
    assert (body["vehicle_id"], body["state"], body["reason"]) == ("v0", "holding", "timeout")
    assert rz.decode_attachment(attachment).gid == rz.gid_of(state_key[0])
    sub.undeclare()
    n_tokens = len([k for k in puts if f"/{zid}/" in k])
    live.close()
    assert wait_for(lambda: sum("DELETE" in kind for kind, _ in events) >= n_tokens, ARRIVAL_S), events


def test_a_sender_process_reaches_the_live_input(spawn):
    """The sender in its own process (as a ROS 2 node would be), over loopback TCP."""
    ep = endpoint(free_tcp_port())
    session = open_session(ZenohOptions(listen=(ep,)))
    inbox: queue.Queue = queue.Queue()
    live = Ros2LiveInput("v4", inbox.put, domain_id=0).open(session)
    try:
        goal = spawn(
            "tests.integration.ros2_publisher", "--connect", ep, "--vehicle-id", "v4", "goal", "5", "6", "-7", "1"
        )
        assert goal.wait(30) == 0, goal.output()
        got = inbox.get(timeout=ARRIVAL_S)
        assert isinstance(got, Goal) and (got.north_m, got.east_m, got.down_m) == pytest.approx((5, 6, -7))
        assert got.yaw_ned_rad == pytest.approx(1.0)
        points = "0,0,0,-2,0;1.5,1,0,-2,0;3,1,1,-2,0"
        plan = spawn("tests.integration.ros2_publisher", "--connect", ep, "--vehicle-id", "v4", "plan", points)
        assert plan.wait(30) == 0, plan.output()
        traj = inbox.get(timeout=ARRIVAL_S)
        assert isinstance(traj, Trajectory) and [p.t_s for p in traj.points] == pytest.approx([0, 1.5, 3])
        assert [(p.north_m, p.east_m) for p in traj.points] == [(0, 0), (1, 0), (1, 1)]
    finally:
        live.close()
        session.close()
