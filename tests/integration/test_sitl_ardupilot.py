"""The ArduPilot persona flown the ArduPilot way over TCP (SERIAL0-style): GUIDED, arm, takeoff, velocity."""

from __future__ import annotations

import time

import pytest

from tests.integration.mavclient import FRAME_LOCAL_NED, MASK_VEL_ONLY, Client, free_port, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CMD_ARM, CMD_TAKEOFF, CMD_SET_INTERVAL = 400, 22, 511
GUIDED, STABILIZE = 4, 0
AUTOPILOT_ARDUPILOTMEGA = 3


def _rel_alt_m(client: Client) -> float:
    return client.latest("GLOBAL_POSITION_INT").relative_alt / 1000.0


def test_ardupilot_guided_arm_takeoff_velocity_guid_timeout(spawn, free_instance):
    inst = free_instance()
    tcp = free_port("tcp")
    start_plant(spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp), "--no-disturbance")
    udp = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=255, compid=190, unused=0.0)
    time.sleep(0.5)
    client = Client(f"tcp:127.0.0.1:{tcp}", sysid=255, compid=190, unused=0.0)  # ArduPilot: no NaN params
    try:
        hb = client.wait_heartbeat(10)
        assert hb is not None and hb.autopilot == AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == STABILIZE
        assert udp.wait_heartbeat(5).autopilot == AUTOPILOT_ARDUPILOTMEGA  # UDP too, as SITL offers
        for msg_id in (32, 33):  # Copter streams nothing until asked: LOCAL_ / GLOBAL_POSITION_INT
            assert client.command(CMD_SET_INTERVAL, msg_id, 50000).result == 0
        # outside GUIDED a velocity target is ignored
        client.send_setpoint(FRAME_LOCAL_NED, MASK_VEL_ONLY, 1.0, 0.0, -1.0)
        t0 = time.monotonic()
        client.conn.mav.set_mode_send(1, 1, GUIDED)  # SET_MODE, as mavutil does for ArduPilot
        assert client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == GUIDED, 3, since=t0)
        assert client.command(CMD_ARM, 1).result == 0
        # GUIDED but landed: velocity ignored until NAV_TAKEOFF
        for _ in range(10):
            client.send_setpoint(FRAME_LOCAL_NED, MASK_VEL_ONLY, 1.0, 0.0, -1.0)
            time.sleep(0.05)
        assert abs(_rel_alt_m(client)) < 0.01 and abs(client.latest("LOCAL_POSITION_NED").x) < 0.01
        assert client.command(CMD_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0).result == 0  # p7: relative altitude
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and _rel_alt_m(client) < 2.9:
            time.sleep(0.05)
        assert 2.9 <= _rel_alt_m(client) < 3.3
        assert client.latest("HEARTBEAT").custom_mode == GUIDED
        # velocity only (3527) north: flies north (the vehicle faces east, so this is body-left: 1/xi14 gain)
        client.setpoint = (FRAME_LOCAL_NED, MASK_VEL_ONLY, 1.0, 0.0, 0.0, 0.0, 0.0)
        time.sleep(3.0)
        client.setpoint = None
        t_stop = time.monotonic()
        lp = client.latest("LOCAL_POSITION_NED")
        assert lp.vx > 1.0 and abs(lp.vy) < 0.3 and lp.x > 1.5
        time.sleep(2.0)  # < GUID_TIMEOUT: still flying the last velocity
        assert client.latest("LOCAL_POSITION_NED").vx > 1.0
        assert client.wait(lambda m: m.get_type() == "STATUSTEXT" and "timeout" in m.text, 3, since=t_stop)
        time.sleep(2.5)  # GUID_TIMEOUT (3 s) zeroed the velocity: the vehicle stops
        assert abs(client.latest("LOCAL_POSITION_NED").vx) < 0.2
    finally:
        client.close()
        udp.close()
