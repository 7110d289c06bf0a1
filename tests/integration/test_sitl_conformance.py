"""sitl-plant against the PX4 rules, over real UDP between two processes (pymavlink client).

What real PX4 does (sysid, ACKs, heartbeats, events, streams, take-off) is probed against both
the plant and the real SITL in test_personas.py."""

from __future__ import annotations

import math
import time

import pytest

from tests.integration.mavclient import FRAME_BODY_NED, MASK_VEL_YAWRATE, Client, px4_mode, start_plant

pytestmark = pytest.mark.integration

CMD_ARM, CMD_SET_MODE, CMD_SET_INTERVAL = 400, 176, 511
OFFBOARD, LOITER, RTL = px4_mode(6), px4_mode(4, 3), px4_mode(4, 5)
STATE_CRITICAL = 5


@pytest.fixture
def px4(spawn, free_instance, request):
    """(plant process, client on 14540+I, instance); extra CLI args via indirect parametrize."""
    inst = free_instance()
    extra = getattr(request, "param", ())
    client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=1, compid=191)
    proc = start_plant(spawn, inst, "--no-disturbance", *extra)
    from tests.integration.test_personas import _register_px4_messages

    _register_px4_messages(client)
    try:
        assert client.wait_heartbeat(10) is not None, proc.output()
        yield proc, client, inst
    finally:
        client.close()


def _climb(client: Client, seconds: float) -> None:
    client.rate_hz = 40.0  # at --speedup 4 the 1 s loss timeout is 0.25 s of wall time
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, -1.0, 0.0, 0.0)
    time.sleep(0.2)
    assert client.command(CMD_ARM, 1).result == 0
    assert client.command(CMD_SET_MODE, 1, 6, 0).result == 0
    time.sleep(seconds)


def test_command_ack_addressed_to_the_sender(px4):
    proc, client, inst = px4
    other = Client(f"udpout:127.0.0.1:{14580 + inst}", sysid=42, compid=190)
    try:
        other.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        t0 = time.monotonic()
        ack = other.command(CMD_SET_INTERVAL, 32, 100000)  # LOCAL_POSITION_NED at 10 Hz
        assert ack is not None and ack.result == 0
        assert (ack.target_system, ack.target_component) == (42, 190)
        time.sleep(0.3)
        # the first client, which did not send the command, saw no ACK for it
        assert not [m for _, m in client.since(t0, "COMMAND_ACK")]
        ack = client.command(CMD_ARM, 1)
        assert (ack.target_system, ack.target_component) == (1, 191)
        # addressed to sysid 1 (not this vehicle's instance + 1): dropped as wrong_target, no ACK
        if client.vehicle_sysid != 1:
            assert client.command(CMD_ARM, 0, target=(1, 1), timeout=0.5) is None
    finally:
        other.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "px4,timeout_s,action",
    [
        ((), 1.0, RTL),
        (("--offboard-timeout", "0.5", "--failsafe", "hold"), 0.5, LOITER),
        (("--speedup", "4", "--offboard-timeout", "2"), 0.5, RTL),
    ],  # 2 s sim
    indirect=["px4"],
    ids=["default-1s-rtl", "0.5s-hold", "speedup-4"],
)
def test_offboard_loss_failsafe_within_200_ms(px4, timeout_s, action):
    """The failsafe's EVENT marks the switch (PX4 sends no STATUSTEXT); the 1 Hz heartbeat shows it later."""
    proc, client, _ = px4
    _climb(client, 3.0)
    assert client.latest("HEARTBEAT").custom_mode == OFFBOARD
    client.setpoint = None
    time.sleep(0.06)
    t_last = client.last_setpoint_sent
    event = client.wait(lambda m: m.get_type() == "EVENT", 3, since=t_last)
    assert event is not None
    t_event = next(t for t, m in client.since(t_last, "EVENT") if m is event)
    delay = t_event - t_last
    hb = client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode != OFFBOARD, 3, since=t_last)
    print(f"offboard loss: timeout {timeout_s} s, failsafe EVENT after {delay:.3f} s")
    assert abs(delay - timeout_s) < min(0.2, timeout_s / 4), delay
    assert hb.custom_mode == action and hb.system_status == STATE_CRITICAL and hb.base_mode & 128
    assert not client.since(t_last, "STATUSTEXT")
    if action == LOITER:
        time.sleep(2.0)  # position hold: the climb stops
        assert abs(client.latest("LOCAL_POSITION_NED").vz) < 0.2


@pytest.mark.slow
def test_body_ned_rotated_by_yaw_only(px4, tmp_path):
    proc, client, _ = px4
    _climb(client, 3.0)  # 1 s spool-up, then the take-off ramp
    # yaw to about 120 deg NED with a yaw-rate command, then fly body-forward and body-right
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.5)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and abs(client.latest("ATTITUDE").yaw - 2.1) > 0.05:
        time.sleep(0.02)
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.0)
    time.sleep(1.5)  # yaw rate decays (M44/C44 = 0.3 s)
    yaw0 = client.latest("ATTITUDE").yaw
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 1.0, 0.5, 0.0, 0.0, 0.0)
    time.sleep(5.0)
    yaw = client.latest("ATTITUDE").yaw
    lp = client.latest("LOCAL_POSITION_NED")
    # Steady body velocity is C^-1 mu: (1/0.5941, 0.5/0.7040) m/s forward/right (Table 1).
    fwd, right = 1.0 / 0.5941, 0.5 / 0.7040
    exp_n = math.cos(yaw) * fwd - math.sin(yaw) * right
    exp_e = math.sin(yaw) * fwd + math.cos(yaw) * right
    assert abs(yaw0 - 2.1) < 0.3 and abs(yaw - yaw0) < 0.02  # yaw-rate 0 held the heading
    # 5 s is ~4.4 time constants of the forward axis (M/C = 1.14 s): within 3% + coupling
    assert math.hypot(lp.vx - exp_n, lp.vy - exp_e) < 0.08 * fwd, (lp, exp_n, exp_e)
    assert abs(lp.vz) < 0.05  # vz is world-down: no climb from pitch


def test_timesync_and_ping_replies(px4):
    proc, client, _ = px4
    t0 = time.monotonic()
    client.conn.mav.timesync_send(0, 123456789)
    reply = client.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789, 2, since=t0)
    assert reply is not None and reply.tc1 > 0  # the plant's clock in ns
    client.conn.mav.ping_send(42, 5, 0, 0)
    ping = client.wait(lambda m: m.get_type() == "PING" and m.seq == 5, 2, since=t0)
    assert (ping.target_system, ping.target_component, ping.time_usec) == (1, 191, 42)  # our sysid 1, compid 191


@pytest.mark.slow
@pytest.mark.parametrize("px4", [("--config", "config/vehicles/arducopter-like.toml")], indirect=True)
def test_autopilot_response_dead_time_over_the_wire(px4):
    """[autopilot_response] of the vehicle file: 0.5 s dead time, 2.5 m/s^2 accel limit, gain 1/xi10."""
    proc, client, _ = px4
    _climb(client, 3.0)
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.0)
    time.sleep(2.0)
    t0 = time.monotonic()
    client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 1.0, 0.0, 0.0, 0.0, 0.0)

    def forward_speed(m):  # spawn yaw 0 ENU = facing east: forward is NED y
        return m.vy

    moving = client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and forward_speed(m) > 0.05, 3, since=t0)
    t_move = next(t for t, m in client.since(t0, "LOCAL_POSITION_NED") if m is moving) - t0
    time.sleep(4.0)
    speed = forward_speed(client.latest("LOCAL_POSITION_NED"))
    print(f"response model: first motion {t_move:.3f} s after the command (dead time 0.5 s), steady {speed:.3f} m/s")
    assert 0.45 < t_move < 0.8, t_move
    assert speed == pytest.approx(1 / 0.935, rel=0.03)
    assert "autopilot response model on" in proc.output()
