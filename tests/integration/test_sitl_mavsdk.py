"""MAVSDK (3.17, bundled mavsdk_server) flies sitl-plant over real UDP: connect, arm, offboard."""

from __future__ import annotations

import asyncio
import math

import pytest

from tests.integration.mavclient import free_port, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.slow]
mavsdk = pytest.importorskip("mavsdk")
from mavsdk import System  # noqa: E402
from mavsdk.offboard import VelocityBodyYawspeed  # noqa: E402

FORWARD_GAIN = 1.0 / 0.5941  # steady forward speed per unit command, 1/xi10 (Table 1)


async def _first(aiter_, pred=lambda _: True, timeout: float = 10.0):
    async def inner():
        async for item in aiter_:
            if pred(item):
                return item

    return await asyncio.wait_for(inner(), timeout)


async def _armable(inst: int, grpc_port: int) -> System:
    """A MAVSDK System connected to instance `inst`, once the vehicle says it is armable."""
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{14540 + inst}")
    try:
        await _first(drone.core.connection_state(), lambda s: s.is_connected, 20)
        await _first(drone.telemetry.health(), lambda h: h.is_local_position_ok and h.is_armable, 15)
    except BaseException:
        drone._stop_mavsdk_server()
        raise
    return drone


async def _fly(inst: int, grpc_port: int) -> dict:
    drone = await _armable(inst, grpc_port)
    try:
        await drone.action.arm()
        await _first(drone.telemetry.armed(), bool, 5)
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 0.0))
        await drone.offboard.start()
        mode = await _first(drone.telemetry.flight_mode(), lambda m: m.name == "OFFBOARD", 5)
        await asyncio.sleep(2.0)  # climb ~2 m
        start = await _first(drone.telemetry.position_velocity_ned())
        heading = (await _first(drone.telemetry.heading())).heading_deg
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(6.0)  # > 5 forward time constants
        end = await _first(drone.telemetry.position_velocity_ned())
        await drone.offboard.stop()  # MAVSDK: DO_SET_MODE AUTO.LOITER
        hold = await _first(drone.telemetry.flight_mode(), lambda m: m.name == "HOLD", 5)
        return {"start": start, "end": end, "heading_deg": heading, "mode": mode.name, "hold": hold.name}
    finally:
        drone._stop_mavsdk_server()


def test_mavsdk_arms_offboard_and_moves_as_commanded(spawn, free_instance):
    inst = free_instance()
    plant = start_plant(spawn, inst, "--no-disturbance")
    result = asyncio.run(asyncio.wait_for(_fly(inst, free_port("tcp")), 90))
    start, end, heading = result["start"], result["end"], math.radians(result["heading_deg"])
    assert result["mode"] == "OFFBOARD" and result["hold"] == "HOLD"
    assert -start.position.down_m > 1.0, "the climb command lifted the vehicle"
    dn = end.position.north_m - start.position.north_m
    de = end.position.east_m - start.position.east_m
    along = dn * math.cos(heading) + de * math.sin(heading)
    across = -dn * math.sin(heading) + de * math.cos(heading)
    v = end.velocity
    speed_along = v.north_m_s * math.cos(heading) + v.east_m_s * math.sin(heading)
    print(
        f"MAVSDK forward 1.0 m/s: moved {along:.2f} m along heading, {across:.2f} m across; "
        f"final speed {speed_along:.3f} m/s (identified gain {FORWARD_GAIN:.3f})"
    )
    assert along > 6.0 and abs(across) < 0.05 * along  # in the commanded direction
    assert speed_along == pytest.approx(FORWARD_GAIN, rel=0.03)  # steady state C^-1 mu, e^-5 of the step left
    assert abs(v.down_m_s) < 0.05  # vz = 0 commanded: the climb has stopped (xi5/xi16 = 0.44 s)
    plant.stop()


async def _arm_offboard_land(inst: int, grpc_port: int) -> dict:
    drone = await _armable(inst, grpc_port)
    try:
        await drone.action.arm()
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 0.0))
        await drone.offboard.start()
        await _first(drone.telemetry.flight_mode(), lambda m: m.name == "OFFBOARD", 5)
        await asyncio.sleep(2.0)  # 6 s of sim time at 3x: spool-up, ramp, climb
        await drone.offboard.stop()  # AUTO.LOITER: brakes and holds against the disturbance
        await asyncio.sleep(2.0)  # 6 s of sim time: stopped at the stopping point
        top = await _first(drone.telemetry.position_velocity_ned())
        await drone.action.land()
        await _first(drone.telemetry.armed(), lambda armed: not armed, 30)  # landed and disarmed itself
        end = await _first(drone.telemetry.position_velocity_ned())
        return {"top": top, "end": end}
    finally:
        drone._stop_mavsdk_server()


def test_mavsdk_arm_offboard_land_lands_and_disarms_under_the_paper_disturbance(spawn, free_instance):
    """The disturbance acts from lift-off (MAVSDK sends no scenario clock): the persona's own loops land
    against it (a LAND at a fixed descent speed, blind to the push, would never reach the ground)."""
    inst = free_instance()
    plant = start_plant(spawn, inst, "--speedup", "3", "--disturbance-clock", "airborne")
    result = asyncio.run(asyncio.wait_for(_arm_offboard_land(inst, free_port("tcp")), 90))
    top, end = result["top"].position, result["end"].position
    drift = math.hypot(end.north_m - top.north_m, end.east_m - top.east_m)
    print(
        f"MAVSDK land under the paper disturbance: from {-top.down_m:.2f} m up, landed {drift:.2f} m "
        f"from where LAND began, at {-end.down_m:.3f} m"
    )
    assert -top.down_m > 1.5 and abs(end.down_m) < 0.05
    assert drift < 0.5  # the same hold criterion as after a hand-back
    plant.stop()
