"""One two-process flight of a CSV trajectory watched the ways drone teams watch one.

sitl-plant (--ros2 truth) and `offboard run --trajectory survey.csv --ros2 --foxglove 0`, real
UDP between them, real zenoh to three listeners: a plain zenoh session subscribing on
rmw_zenoh's keys (CDR decoded by tests/cdr_reader.py, not by rosbags), a Foxglove WebSocket
client (tests/integration/foxglove_client.py, not foxglove-sdk) and `offboard record`,
whose MCAP is read back with the mcap reader. --speedup 2 on both sides, bounded in time."""

from __future__ import annotations

import csv
import json
import re
import time

import numpy as np
import pytest

from flightspec.ros2 import rmw_zenoh as rz
from offboard.ports import free_port
from offboard.telemetry.session import ZenohOptions, open_session
from tests import cdr_reader
from tests.conftest import CONFIG, wait_for
from tests.integration.foxglove_client import FoxgloveClient
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 2.0
HOVER = CONFIG / "scenarios" / "hover.toml"  # its disturbance: x 1.0, y -0.5 (command units)
SURVEY = CONFIG / "trajectories" / "survey.csv"
ODOM_HASH = "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"  # published value


def test_csv_trajectory_flown_two_process_seen_over_ros2_foxglove_and_mcap(spawn, free_instance, tmp_path):
    inst, ep = free_instance(), endpoint(free_tcp_port())
    vid = f"v{inst}"
    plant = spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--speedup",
        str(SPEEDUP),
        "--scenario",
        str(HOVER),
        "--gcs-target",
        f"127.0.0.1:{free_port()}",
        "--zenoh",
        "--ros2",
        "--zenoh-listen",
        ep,
    )
    watcher = open_session(ZenohOptions(connect=(ep,)))
    ros: list[tuple[str, float, bytes, bytes]] = []
    states: list[dict] = []
    tokens: list[tuple[str, str]] = []
    subs = [
        watcher.declare_subscriber(
            "0/**",
            lambda s: ros.append(
                (
                    str(s.key_expr),
                    time.monotonic(),
                    s.payload.to_bytes(),
                    s.attachment.to_bytes() if s.attachment is not None else b"",
                )
            ),
        ),
        watcher.declare_subscriber(f"offboard/{vid}/state", lambda s: states.append(json.loads(s.payload.to_bytes()))),
        watcher.liveliness().declare_subscriber(
            "@ros2_lv/0/**", lambda s: tokens.append((str(s.kind), str(s.key_expr))), history=True
        ),
    ]
    mcap = tmp_path / "flight.mcap"
    record = spawn("offboard.cli", "record", "--out", str(mcap), "--zenoh-connect", ep)
    report = tmp_path / "report"
    run = spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--connect-timeout",
        "20",
        "--scenario",
        str(HOVER),
        "--trajectory",
        str(SURVEY),
        "--controller",
        "adaptive_mod",
        "--ros2",
        "--foxglove",
        "0",
        "--zenoh-connect",
        ep,
        "--report",
        str(report),
        "--no-figures",
    )
    url = wait_for(lambda: re.search(r"foxglove: live at (ws://\S+)", run.output()), 30)
    assert url, run.output()[-2000:]
    fox = FoxgloveClient(url.group(1)).start()
    try:
        assert run.wait(timeout=90) == 0, run.output()[-3000:]
    finally:
        fox.stop()
    time.sleep(0.5)
    offboard_tokens_gone = [k for kind, k in tokens if "DELETE" in kind and "/offboard" in k]
    record.stop()
    plant.stop()
    for s in subs:
        s.undeclare()
    watcher.close()
    out = run.output()
    assert fox.error is None, repr(fox.error)

    # --- the flight: the CSV flown in the track phase, and its tracking figures ---------------------
    with open(report / "adaptive_mod.csv") as fh:
        rows = list(csv.DictReader(fh))
    eta = np.array([[float(r[f"eta_{a}"]) for a in "xyz"] for r in rows])
    ref = np.array([[float(r[f"eta_ref_{a}"]) for a in "xyz"] for r in rows])
    err = np.linalg.norm(eta - ref, axis=1)
    rmse, worst = float(np.sqrt(np.mean(err**2))), float(err.max())
    print(f"CSV survey under hover's push: {len(rows)} steps, position RMSE {rmse:.3f} m, max {worst:.3f} m")
    t = np.array([float(r["t"]) for r in rows])
    assert t[-1] - t[0] == pytest.approx(25.0, abs=0.2)  # the CSV's 25 s, flown to the end
    assert len(rows) > 0.6 * 25 * 30  # 750 periods; a loaded 2-core host skips late ones
    assert np.ptp(ref[:, 0]) > 4.0 and np.ptp(ref[:, 1]) > 3.9  # the reference is the survey, not a hover
    # centimetres on an idle host; the bounds leave room for a heavily loaded one
    assert rmse < 0.12 and worst < 0.6, (rmse, worst)

    # --- ROS 2 over zenoh: keys, CDR values and frames against the flight's own telemetry -----------
    key = f"0/{vid}/odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}"
    odom = [(t, p, a) for k, t, p, a in ros if k == key]
    assert len(odom) >= 0.95 * len(states) > 500, (len(odom), len(states))
    by_position: dict[tuple, list] = {}  # a vehicle standing still repeats its position, not its yaw
    for s in states:
        if None not in s["eta"]:
            by_position.setdefault(tuple(s["eta"][:3]), []).append(s)
    matched = 0
    for _t, payload, _a in odom:
        o = cdr_reader.odometry(payload)
        assert o["header"]["frame_id"] == "odom" and o["child_frame_id"] == "base_link"
        same_place = by_position.get(tuple(o["pose"]["position"]), [])
        if same_place:
            matched += 1
            yaw = cdr_reader.yaw_of(o["pose"]["orientation"])
            s = next((v for v in same_place if v["eta"][3] == pytest.approx(yaw, abs=1e-9)), None)
            assert s is not None, (yaw, [v["eta"][3] for v in same_place])
            assert list(o["linear"]) == s["nu"][:3] and o["angular"][2] == s["nu"][3]
    assert matched >= 0.95 * len(odom), (matched, len(odom))
    z = [cdr_reader.odometry(p)["pose"]["position"][2] for _t, p, _a in odom]
    assert max(z) == pytest.approx(3.5, abs=0.2)  # ENU: the CSV's z_m up, 3.0-3.5 m
    atts = [rz.decode_attachment(a) for _t, _p, a in odom]
    seqs = [a.sequence_number for a in atts]
    assert seqs == sorted(seqs) and len(set(a.gid for a in atts)) == 1  # one publisher, ordered
    assert seqs[-1] - seqs[0] + 1 == len(seqs)  # nothing lost on loopback
    assert all(
        cdr_reader.odometry(p)["header"]["stamp_ns"] == a.source_timestamp_ns
        for (_t, p, _a), a in zip(odom[:50], atts[:50])
    )
    cmd = [cdr_reader.twist_stamped(p) for k, _t, p, _a in ros if k.startswith(f"0/{vid}/cmd_vel/")]
    assert len(cmd) > 500 and {c["header"]["frame_id"] for c in cmd} == {"base_link"}
    assert max(abs(c["linear"][0]) for c in cmd) > 0.2  # it flew: commands are not all zero
    truth = [cdr_reader.odometry(p) for k, _t, p, _a in ros if k.startswith(f"0/{vid}/truth/odom/")]
    assert len(truth) > 300 and truth[-1]["child_frame_id"] == "truth/base_link"
    assert truth[-1]["pose"]["position"][2] == pytest.approx(z[-1], abs=0.3)  # truth and measured agree
    path = [cdr_reader.path(p) for k, _t, p, _a in ros if k.startswith(f"0/{vid}/reference/path/")]
    assert path and len(path[-1]["poses"]) > 100
    trail = [cdr_reader.path(p) for k, _t, p, _a in ros if k.startswith(f"0/{vid}/path/")]
    assert trail and trail[-1]["poses"][-1]["position"][2] > 2.5  # the flown path, up to the end

    # --- liveliness: what `ros2 topic list` / `ros2 node list` are built from --------------------------
    puts = {k for kind, k in tokens if "PUT" in kind}
    assert any(k.endswith(f"/NN/%/%{vid}/offboard") for k in puts), puts
    assert any(k.endswith(f"/NN/%/%{vid}/sitl_plant") for k in puts), puts
    mp = [k for k in puts if f"/MP/%/%{vid}/offboard/%{vid}%odom/" in k]
    assert len(mp) == 1 and rz.gid_of(mp[0]) == atts[0].gid  # the gid is the token's hash
    assert len(offboard_tokens_gone) >= 9, offboard_tokens_gone  # node + publishers leave with it

    # --- Foxglove live: decodable messages at >= 25 Hz during the flight ------------------------------
    tf_decode = fox.decoder("/tf")
    tf = [(t, tf_decode(p)) for topic, t, p in fox.messages if topic == "/tf"]
    timing = [(t, json.loads(p)) for topic, t, p in fox.messages if topic == f"/{vid}/timing"]
    assert fox.channel("/tf")["schemaName"] == "foxglove.FrameTransform"
    assert fox.channel(f"/{vid}/reference/path")["schemaName"] == "foxglove.PosesInFrame"
    poses = fox.decoder(f"/{vid}/path")
    trail = [poses(p) for topic, _t, p in fox.messages if topic == f"/{vid}/path"]
    assert trail and trail[-1].frame_id == "odom" and len(trail[-1].poses) > 100
    track = [(t, m) for t, m in tf if m.translation.z > 2.8]  # at the CSV's height: the track phase
    rate = (len(track) - 1) / (track[-1][0] - track[0][0])
    print(
        f"Foxglove /tf: {len(tf)} messages, {rate:.1f} Hz wall in the track phase (control loop at "
        f"{30 * SPEEDUP:.0f} Hz wall)"
    )
    assert rate >= 25.0
    m = track[len(track) // 2][1]
    assert (m.parent_frame_id, m.child_frame_id) == ("odom", "base_link")
    assert (m.translation.x, m.translation.y, m.translation.z) in by_position
    assert len(timing) > 500 and all(tm["solve_ms"] is None or tm["solve_ms"] >= 0 for _t, tm in timing)

    # --- offboard record: ROS 2 well-known schemas in the MCAP ----------------------------------------
    from mcap.reader import make_reader

    channels, last_path = {}, None
    with mcap.open("rb") as fh:
        for sch, ch, msg in make_reader(fh).iter_messages():
            channels[ch.topic] = (sch.name, sch.encoding, ch.message_encoding)
            if ch.topic == f"/{vid}/path":
                last_path = cdr_reader.path(msg.data)
    for topic, name in [
        (f"/{vid}/odom", "nav_msgs/msg/Odometry"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        (f"/{vid}/reference/path", "nav_msgs/msg/Path"),
        (f"/{vid}/path", "nav_msgs/msg/Path"),
        (f"/{vid}/cmd_vel", "geometry_msgs/msg/TwistStamped"),
        (f"/{vid}/truth/odom", "nav_msgs/msg/Odometry"),
    ]:
        assert channels.get(topic) == (name, "ros2msg", "cdr"), (topic, channels.get(topic))
    assert last_path is not None and len(last_path["poses"]) > 300 and last_path["header"]["frame_id"] == "odom"
    assert "ROS 2: " in out and "foxglove: " in out and "0 dropped" in out
