"""ROS 2 over Zenoh: rmw_zenoh's key, token and attachment formats held against the examples of
its design document, type hashes against published values, CDR read back by an independent
reader, liveliness tokens over a real zenoh session, and the MCAP's well-known channels."""

import math
import struct
import time

import numpy as np
import pytest

from flightspec.ros2 import messages as msgs
from flightspec.ros2 import rmw_zenoh as rz
from offboard.telemetry.recording import McapRecorder
from offboard.telemetry.ros2_sink import Ros2Sink
from offboard.telemetry.session import ZenohOptions, open_session
from tests import cdr_reader
from tests.conftest import wait_for
from tests.unit.telemetry.test_listener_recording import controller_events, truth_events
from tests.unit.telemetry.test_schema import sample
from tests.zenoh_ports import endpoint, free_tcp_port

# published in rmw_zenoh's design document and by `ros2 topic info -v` on Jazzy
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
KNOWN_HASHES = {
    "std_msgs/msg/String": STRING_HASH,
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
}


@pytest.mark.parametrize("msgtype", sorted(KNOWN_HASHES))
def test_type_hashes_are_the_published_ones(msgtype):
    assert msgs.type_hash(msgtype) == KNOWN_HASHES[msgtype]


def test_keys_and_tokens_reproduce_the_design_document_examples():
    assert (
        rz.topic_keyexpr(0, "/chatter", "std_msgs/msg/String", STRING_HASH)
        == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert (
        rz.topic_keyexpr(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH)
        == f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert (
        rz.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "", "listener")
        == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    )
    assert rz.qos_keyexpr(depth=7) == "::,7:,:,:,,"
    assert rz.entity_token(
        2,
        "8b20917502ee955ac4476e0266340d5c",
        0,
        10,
        rz.PUBLISHER,
        "",
        "talker",
        "/chatter",
        "std_msgs/msg/String",
        STRING_HASH,
        rz.qos_keyexpr(depth=7),
    ) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        f"{STRING_HASH}/::,7:,:,:,,"
    )
    assert rz.qos_keyexpr(rz.BEST_EFFORT, depth=42) == "2::,:,:,:,,"  # defaults leave a field empty


def test_attachment_layout_and_gid():
    token = "@ros2_lv/0/abc/0/10/MP/%/%v0/offboard/%v0%odom/nav_msgs::msg::dds_::Odometry_/H/::,10:,:,:,,"
    gid = rz.gid_of(token)
    assert len(gid) == 16 and gid == rz.gid_of(token) and gid != rz.gid_of(token + "x")
    data = rz.encode_attachment(7, 1_700_000_000_123_456_789, gid)
    assert len(data) == 33 and data[16] == 16  # int64, int64, length byte, 16-byte gid
    assert struct.unpack_from("<qq", data) == (7, 1_700_000_000_123_456_789) and data[17:] == gid
    back = rz.decode_attachment(data)
    assert (back.sequence_number, back.source_timestamp_ns, back.gid) == (7, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError):
        rz.decode_attachment(data[:-1])


def test_bad_names_are_refused_with_the_reason():
    with pytest.raises(rz.Ros2NameError, match="token '3d'"):
        rz.check_name("/3d/odom", "topic")
    with pytest.raises(ValueError, match="ROS 2 namespace"):
        Ros2Sink("v-1")  # '-' is fine for zenoh, not for ROS


def test_cdr_from_rosbags_reads_back_with_the_independent_reader():
    eta, nu = (1.5, -2.25, 3.0, 2.5), (0.3, -0.1, 0.2, -0.4)
    o = cdr_reader.odometry(msgs.serialize(msgs.odometry(1_700_000_000_500_000_000, eta, nu), msgs.ODOMETRY))
    assert o["header"] == {"stamp_ns": 1_700_000_000_500_000_000, "frame_id": "odom"}
    assert o["child_frame_id"] == "base_link"
    assert o["pose"]["position"] == eta[:3] and o["linear"] == nu[:3] and o["angular"] == (0.0, 0.0, nu[3])
    assert cdr_reader.yaw_of(o["pose"]["orientation"]) == pytest.approx(eta[3], abs=1e-12)
    assert np.linalg.norm(o["pose"]["orientation"]) == pytest.approx(1.0, abs=1e-15)
    p = cdr_reader.path(msgs.serialize(msgs.path(5, [eta, eta]), msgs.PATH))
    assert len(p["poses"]) == 2 and p["poses"][1]["position"] == eta[:3]
    t = cdr_reader.twist_stamped(msgs.serialize(msgs.twist_stamped(5, (1, 2, 3, 4)), msgs.TWIST_STAMPED))
    assert t["linear"] == (1, 2, 3) and t["angular"] == (0, 0, 4) and t["header"]["frame_id"] == "base_link"


def test_sink_tokens_appear_and_vanish_on_a_real_session():
    ep = endpoint(free_tcp_port())
    watcher = open_session(ZenohOptions(listen=(ep,)))
    seen: list[tuple[str, str]] = []
    data: list = []
    try:
        lv = watcher.liveliness().declare_subscriber(
            "@ros2_lv/0/**", lambda s: seen.append((str(s.kind), str(s.key_expr)))
        )
        sub = watcher.declare_subscriber(
            "0/**", lambda s: data.append((str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes()))
        )
        sink = Ros2Sink("v7", ZenohOptions(connect=(ep,))).open()
        assert sink.unavailable is None
        n_topics = len(sink.node.publishers)
        assert wait_for(lambda: len(seen) >= 1 + n_topics, 10.0), seen
        puts = [k for kind, k in seen if "PUT" in kind]
        node = [k for k in puts if "/NN/" in k]
        assert node == [f"@ros2_lv/0/{sink.node.zid}/0/0/NN/%/%v7/offboard"]
        odom = [k.split("/") for k in puts if "%v7%odom/" in k]
        assert len(odom) == 1 and len(odom[0]) == 13  # @ros2_lv ... qos: 13 chunks
        assert odom[0][5:12] == [
            "MP",
            "%",
            "%v7",
            "offboard",
            "%v7%odom",
            "nav_msgs::msg::dds_::Odometry_",
            KNOWN_HASHES["nav_msgs/msg/Odometry"],
        ]
        # the samples arrive on the key the token names, with an attachment naming the same publisher
        sink.publish(sample(vehicle_id="v7", seq=0))
        assert wait_for(lambda: any("/odom/" in k for k, _, _ in data), 5.0)
        key, payload, att = next(d for d in data if "/odom/" in d[0])
        assert key == f"0/v7/odom/nav_msgs::msg::dds_::Odometry_/{KNOWN_HASHES['nav_msgs/msg/Odometry']}"
        a = rz.decode_attachment(att)
        assert a.sequence_number == 1 and a.gid == rz.gid_of("/".join(odom[0]))
        assert abs(a.source_timestamp_ns - time.time_ns()) < 5e9
        assert cdr_reader.odometry(payload)["header"]["stamp_ns"] == a.source_timestamp_ns
        sink.close()
        assert wait_for(lambda: sum("DELETE" in kind for kind, _ in seen) >= 1 + n_topics, 10.0), seen
        lv.undeclare(), sub.undeclare()
    finally:
        watcher.close()


def test_recording_has_ros2_well_known_channels(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "r.mcap"
    with McapRecorder(path) as rec:
        for k in range(45):  # 1.5 s at 30 Hz
            stamp = 100.0 + k / 30
            for ev in truth_events("v1", k, stamp - 0.001, (0.5, 0, 0, 0)):
                rec.write(ev)
            s = sample(vehicle_id="v1", seq=k, t_s=k / 30, eta=(0.1 * k, 2.0, 3.0, 0.5))
            for ev in controller_events(s, stamp, stamp + 0.001):
                rec.write(ev)
    assert rec.messages == 45 * 9 and rec.ros2_messages > 45 * 7
    channels, odoms, paths = {}, [], []
    with path.open("rb") as fh:
        for sch, ch, m in make_reader(fh).iter_messages():
            channels[ch.topic] = (sch.name, sch.encoding, ch.message_encoding)
            if ch.topic == "/v1/odom":
                odoms.append(cdr_reader.odometry(m.data))
            elif ch.topic == "/v1/path":
                paths.append(cdr_reader.path(m.data))
    for topic, name in [
        ("/v1/odom", "nav_msgs/msg/Odometry"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/v1/path", "nav_msgs/msg/Path"),
        ("/v1/reference/path", "nav_msgs/msg/Path"),
        ("/v1/reference/pose", "geometry_msgs/msg/PoseStamped"),
        ("/v1/cmd_vel", "geometry_msgs/msg/TwistStamped"),
        ("/v1/solver/timing", "geometry_msgs/msg/Vector3Stamped"),
        ("/v1/truth/odom", "nav_msgs/msg/Odometry"),
    ]:
        assert channels[topic] == (name, "ros2msg", "cdr"), topic
    assert channels["offboard/v1/state"] == ("offboard.state", "jsonschema", "json")  # JSON kept beside
    assert [o["pose"]["position"][0] for o in odoms] == pytest.approx([0.1 * k for k in range(45)])
    assert len(paths) == 2 and len(paths[-1]["poses"]) == 31  # at t = 0 s and 1 s: all states so far
    assert math.isclose(odoms[-1]["header"]["stamp_ns"], (100.0 + 44 / 30) * 1e9, abs_tol=1e3)


def test_heading_quaternion_round_trips_and_agrees_with_offboard_frames():
    """REP 103: base_link x (forward) turned by the quaternion points psi CCW from east in ENU,
    the same rotation offboard/frames.py applies to the model's body velocities."""
    from offboard.frames import vel_body_flu_to_world_enu_m_s, wrap_pi

    for psi in np.linspace(-3 * math.pi, 3 * math.pi, 37):
        q = msgs.quaternion_from_yaw(psi)
        assert (
            msgs.yaw_from_quaternion(*q) == pytest.approx(wrap_pi(psi), abs=1e-12)
            or abs(abs(wrap_pi(psi)) - math.pi) < 1e-9
        )
        x, y, z, w = q
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        v_body = np.array([0.7, -0.2, 0.3])
        np.testing.assert_allclose(rot @ v_body, vel_body_flu_to_world_enu_m_s(v_body, psi), atol=1e-12)


def test_plant_truth_and_the_recorders_truth_mapping_agree_byte_for_byte():
    """sitl_plant/ros2.py and offboard's truth_messages are two copies (the packages never import
    each other): the same truth must give the same CDR on the same topics."""
    from offboard.telemetry.ros2_sink import truth_messages
    from sitl_plant.ros2 import Ros2Truth
    from sitl_plant.telemetry import truth_payloads

    class Pub:
        def put(self, cdr, stamp_ns):
            self.cdr, self.stamp_ns = cdr, stamp_ns

    plant = Ros2Truth("v2")
    plant._pubs = {"truth/odom": Pub(), "truth/disturbance": Pub()}
    item = (
        3,
        1.5,
        1_700_000_001.25,
        (1.0, -2.0, 4.0, 0.3),
        (0.2, 0.1, -0.1, 0.05),
        (0.5, -0.5, 0.0, 0.1),
        1.4,
        "OFFBOARD",
        True,
    )
    plant._emit(item)
    payloads = truth_payloads("v2", *item[:2], item[2], *item[3:])
    for topic, payload in payloads.items():
        ((ros_topic, msgtype, msg),) = truth_messages(topic, payload, int(item[2] * 1e9))
        assert plant._pubs[ros_topic].cdr == msgs.serialize(msg, msgtype), ros_topic
