"""sitl-plant against the PX4 rules, over real UDP between two processes (pymavlink client)."""

from __future__ import annotations

import math
import time

import pytest

from tests.integration.mavclient import (FRAME_BODY_NED, MASK_VEL_YAWRATE, Client,
                                         px4_mode, start_plant)

pytestmark = pytest.mark.integration

CMD_ARM, CMD_SET_MODE, CMD_SET_INTERVAL = 400, 176, 511
OFFBOARD, LOITER = px4_mode(6), px4_mode(4, 3)
STATE_CRITICAL = 5


@pytest.fixture
def px4(spawn, free_instance, request):
    """(plant process, client on 14540+I, instance); extra CLI args via indirect parametrize."""
    inst = free_instance()
    extra = getattr(request, "param", ())
    client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=1, compid=191)
    proc = start_plant(spawn, inst, "--no-disturbance", *extra)
    try:
        assert client.wait_heartbeat(10) is not None, proc.output()
        yield proc, client, inst
    finally:
        client.close()


def _climb(client: Client, seconds: float) -> None:
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, -1.0, 0.0, 0.0)
    time.sleep(0.2)
    assert client.command(CMD_ARM, 1).result == 0
    assert client.command(CMD_SET_MODE, 1, 6, 0).result == 0
    time.sleep(seconds)


def test_offboard_refused_without_setpoints_accepted_with_one(px4):
    proc, client, _ = px4
    ack = client.command(CMD_SET_MODE, 1, 6, 0)
    assert ack is not None and ack.result != 0          # no setpoint yet: refused
    hb = client.wait(lambda m: m.get_type() == "HEARTBEAT", 2, since=time.monotonic())
    assert hb.custom_mode != OFFBOARD
    client.send_setpoint(FRAME_BODY_NED, MASK_VEL_YAWRATE, 0, 0, 0)   # one fresh setpoint (as MAVSDK)
    time.sleep(0.05)
    ack = client.command(CMD_SET_MODE, 1 | 128, 6, 0)    # p1 is a flag set: 129 still means custom mode
    assert ack is not None and ack.result == 0
    hb = client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD, 2)
    assert hb is not None and hb.base_mode & 1


def test_command_ack_addressed_to_the_sender(px4):
    proc, client, inst = px4
    other = Client(f"udpout:127.0.0.1:{14580 + inst}", sysid=42, compid=190)
    try:
        other.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        t0 = time.monotonic()
        ack = other.command(CMD_SET_INTERVAL, 32, 100000)   # LOCAL_POSITION_NED at 10 Hz
        assert ack is not None and ack.result == 0
        assert (ack.target_system, ack.target_component) == (42, 190)
        time.sleep(0.3)
        # the first client, which did not send the command, saw no ACK for it
        assert not [m for _, m in client.since(t0, "COMMAND_ACK")]
        ack = client.command(CMD_ARM, 1)
        assert (ack.target_system, ack.target_component) == (1, 191)
    finally:
        other.close()


@pytest.mark.parametrize("px4,timeout_s", [((), 1.0), (("--offboard-timeout", "0.5"), 0.5),
                                           (("--speedup", "4"), 0.25)],      # 1 s of sim time at 4x
                         indirect=["px4"], ids=["default-1s", "0.5s", "speedup-4"])
def test_offboard_loss_failsafe_within_200_ms(px4, timeout_s):
    proc, client, _ = px4
    _climb(client, 1.5)
    assert client.latest("HEARTBEAT").custom_mode == OFFBOARD
    client.setpoint = None
    time.sleep(0.06)
    t_last = client.last_setpoint_sent
    hb = client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode != OFFBOARD, 3, since=t_last)
    assert hb is not None
    t_hb = next(t for t, m in client.since(t_last, "HEARTBEAT") if m is hb)
    delay = t_hb - t_last
    print(f"offboard loss: timeout {timeout_s} s, failsafe HEARTBEAT after {delay:.3f} s")
    assert abs(delay - timeout_s) < min(0.2, timeout_s / 4), delay
    assert hb.custom_mode == LOITER and hb.system_status == STATE_CRITICAL and hb.base_mode & 128
    assert client.wait(lambda m: m.get_type() == "STATUSTEXT" and "Failsafe" in m.text, 1, since=t_last)
    time.sleep(2.0)   # position hold: the climb stops
    assert abs(client.latest("LOCAL_POSITION_NED").vz) < 0.2


def test_body_ned_rotated_by_yaw_only(px4, tmp_path):
    proc, client, _ = px4
    _climb(client, 1.0)
    # yaw to about 120 deg NED with a yaw-rate command, then fly body-forward and body-right
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.5)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and abs(client.latest("ATTITUDE").yaw - 2.1) > 0.05:
        time.sleep(0.02)
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.0)
    time.sleep(1.5)                                   # yaw rate decays (M44/C44 = 0.3 s)
    yaw0 = client.latest("ATTITUDE").yaw
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 1.0, 0.5, 0.0, 0.0, 0.0)
    time.sleep(5.0)
    yaw = client.latest("ATTITUDE").yaw
    lp = client.latest("LOCAL_POSITION_NED")
    # Steady body velocity is C^-1 mu: (1/0.5941, 0.5/0.7040) m/s forward/right (Table 1).
    fwd, right = 1.0 / 0.5941, 0.5 / 0.7040
    exp_n = math.cos(yaw) * fwd - math.sin(yaw) * right
    exp_e = math.sin(yaw) * fwd + math.cos(yaw) * right
    assert abs(yaw0 - 2.1) < 0.3 and abs(yaw - yaw0) < 0.02   # yaw-rate 0 held the heading
    # 5 s is ~4.4 time constants of the forward axis (M/C = 1.14 s): within 3% + coupling
    assert math.hypot(lp.vx - exp_n, lp.vy - exp_e) < 0.08 * fwd, (lp, exp_n, exp_e)
    assert abs(lp.vz) < 0.05                          # vz is world-down: no climb from pitch


def test_stream_rates_within_15_percent(px4):
    proc, client, _ = px4
    time.sleep(1.0)
    t0 = time.monotonic()
    time.sleep(5.0)
    msgs = client.since(t0)
    span = msgs[-1][0] - t0
    counts: dict[str, int] = {}
    for _, m in msgs:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    expected = {"LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50,
                "GLOBAL_POSITION_INT": 50, "ALTITUDE": 10, "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5,
                "HEARTBEAT": 1}
    rates = {k: counts.get(k, 0) / span for k in expected}
    print("measured stream rates (Hz) over %.2f s: %s" % (span, {k: round(v, 2) for k, v in rates.items()}))
    for kind, hz in expected.items():
        assert abs(rates[kind] - hz) <= 0.15 * hz + (1.0 / span if hz < 2 else 0), (kind, rates[kind])
    # SET_MESSAGE_INTERVAL changes a rate
    assert client.command(CMD_SET_INTERVAL, 32, 100000).result == 0
    time.sleep(0.3)
    t1 = time.monotonic()
    time.sleep(3.0)
    n = len(client.since(t1, "LOCAL_POSITION_NED"))
    assert abs(n / 3.0 - 10.0) <= 1.5, n


def test_timesync_and_ping_replies(px4):
    proc, client, _ = px4
    t0 = time.monotonic()
    client.conn.mav.timesync_send(0, 123456789)
    reply = client.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789, 2, since=t0)
    assert reply is not None and reply.tc1 > 0          # the plant's clock in ns
    client.conn.mav.ping_send(42, 5, 0, 0)
    ping = client.wait(lambda m: m.get_type() == "PING" and m.seq == 5, 2, since=t0)
    assert (ping.target_system, ping.target_component, ping.time_usec) == (1, 191, 42)


@pytest.mark.parametrize("px4", [("--config", "config/vehicles/arducopter-like.toml")], indirect=True)
def test_autopilot_response_dead_time_over_the_wire(px4):
    """[autopilot_response] of the vehicle file: 0.5 s dead time, 2.5 m/s^2 accel limit, gain 1/xi10."""
    proc, client, _ = px4
    _climb(client, 3.0)
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.0)
    time.sleep(2.0)
    t0 = time.monotonic()
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 1.0, 0.0, 0.0, 0.0, 0.0)

    def forward_speed(m):   # spawn yaw 0 ENU = facing east: forward is NED y
        return m.vy

    moving = client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and forward_speed(m) > 0.05, 3, since=t0)
    t_move = next(t for t, m in client.since(t0, "LOCAL_POSITION_NED") if m is moving) - t0
    time.sleep(4.0)
    speed = forward_speed(client.latest("LOCAL_POSITION_NED"))
    print(f"response model: first motion {t_move:.3f} s after the command (dead time 0.5 s), steady {speed:.3f} m/s")
    assert 0.45 < t_move < 0.8, t_move
    assert speed == pytest.approx(1 / 0.935, rel=0.03)
    assert "autopilot response model on" in proc.output()
