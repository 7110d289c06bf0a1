"""A plant that was not run for a while (a loaded host) sees the setpoints as the vehicle would have.

sitl-plant is stopped (SIGSTOP) for 2 s while the companion keeps streaming at 20 Hz into its socket,
then continued. Each datagram carries the kernel's arrival time, and the plant runs its physics and
timers up to each one before handling it, so the stream has no gap and PX4's offboard-loss failsafe
(1 s) does not fire. Handled all at once after catching up, the same stream would look 2 s silent
and the vehicle would go to RTL.
"""

from __future__ import annotations

import signal
import time

import pytest

from offboard.ports import instance_ports, port_free
from tests.integration.mavclient import FRAME_BODY_NED, MASK_VEL_YAWRATE, Client, px4_mode, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CMD_ARM, CMD_SET_MODE = 400, 176
OFFBOARD = px4_mode(6)


def test_a_plant_stopped_for_2_s_keeps_offboard_when_the_stream_kept_coming(spawn):
    inst = next(i for i in range(150, 250) if all(port_free(p) for p in instance_ports(i)))
    client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=1, compid=191)
    plant = start_plant(spawn, inst, "--no-disturbance", "--tcp-port", "0").popen
    try:
        assert client.wait_heartbeat(20) is not None, "no heartbeat from sitl-plant"
        client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, -1.0, 0.0, 0.0)  # 1 m/s up
        time.sleep(0.5)
        assert client.command(CMD_SET_MODE, 1, 6, 0).result == 0
        assert client.command(CMD_ARM, 1).result == 0
        up = client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z <= -2.0, 10)
        assert up is not None, "did not climb to 2 m"
        client.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, 0.0, 0.0, 0.0)  # hover
        time.sleep(0.5)
        plant.send_signal(signal.SIGSTOP)
        time.sleep(2.0)  # the stream goes on into its socket
        t_cont = time.monotonic()
        plant.send_signal(signal.SIGCONT)
        time.sleep(2.5)  # >= two 1 Hz heartbeats after catching up
        modes = [m.custom_mode for _, m in client.since(t_cont, "HEARTBEAT") if m.get_srcComponent() == 1]
        assert len(modes) >= 2, modes
        assert all(mode == OFFBOARD for mode in modes), f"left OFFBOARD after the stall: {modes}"
        assert client.latest("HEARTBEAT").base_mode & 128, "disarmed"
    finally:
        client.close()
        plant.send_signal(signal.SIGCONT)  # the fixture then stops it
