"""The persona tables and the setpoint decoding alone: pure functions, no vehicle."""

import math

from sitl_plant import personas
from sitl_plant.autopilot import stopping_point
from sitl_plant.personas import Mode
from sitl_plant.setpoints import decode_setpoint


def test_heartbeat_fields_per_persona():
    assert personas.base_mode(True, Mode.OFFBOARD, True) == 145 and personas.base_mode(True, Mode.OFFBOARD, False) == 1
    assert personas.base_mode(True, Mode.LOITER, True) == 128 | 29  # custom, stabilize, guided, auto, armed
    assert personas.base_mode(False, Mode.STABILIZE, False) == 1 | 16 | 64  # manual, not guided
    assert personas.custom_mode(True, Mode.LOITER) == 0x03040000 and personas.custom_mode(False, Mode.GUIDED) == 4
    assert personas.system_status(True, Mode.OFFBOARD, False, False, True) == personas.STATE_UNINIT
    assert personas.system_status(False, Mode.GUIDED, True, True, False) == personas.STATE_CRITICAL
    assert personas.landed_state(Mode.AP_RTL, True, False, "hold", True) == personas.LANDED_LANDING
    assert personas.landed_state(Mode.GUIDED, True, True, "takeoff", False) == personas.LANDED_TAKEOFF


def test_mode_numbers_and_takeoff_altitude():
    assert personas.mode_for_numbers(True, 6, 7) is Mode.OFFBOARD  # a main mode without sub modes
    assert personas.mode_for_numbers(True, 4, 6) is Mode.LAND and personas.mode_for_numbers(True, 4, 9) is None
    assert personas.mode_for_numbers(False, 17, 0) is Mode.AP_BRAKE
    assert personas.takeoff_altitude_m(True, 493.0, 2.5, 488.0) == 5.0  # AMSL above home
    assert personas.takeoff_altitude_m(True, 3.0, 2.5, 488.0) == 3.0  # below home: relative
    assert personas.takeoff_altitude_m(False, math.nan, 2.5, 488.0) == 2.5


def test_decode_setpoint_faults_and_yaw_modes():
    z3 = (0.0, 0.0, 0.0)
    assert decode_setpoint(0xFFF, z3, z3, 0.0, 0.0) == "bad_type_mask"
    assert decode_setpoint(1479, z3, (math.nan, 0.0, 0.0), 0.0, 0.0) == "nan_setpoint"
    assert decode_setpoint(1479, z3, (25.0, 0.0, 0.0), 0.0, 0.0) == "absurd_setpoint"
    assert decode_setpoint(1479, z3, (1.0, 0.0, 0.0), 0.0, 0.5) == ("velocity", (1.0, 0.0, 0.0), "rate", 0.5)
    assert decode_setpoint(0x9F8, (1.0, 2.0, -3.0), z3, 0.3, 0.0) == ("position", (1.0, 2.0, -3.0), "angle", 0.3)
    assert decode_setpoint(0x1C7 | 3072, z3, z3, 0.0, 0.0)[2] == "hold"


def test_stopping_point_brakes_along_the_velocity():
    xi = tuple(float(i + 1) for i in range(19))
    assert stopping_point((1.0, 2.0, 3.0, 0.0), (0.0,) * 4, xi) == (1.0, 2.0, 3.0, 0.0)
    x, y, z, psi = stopping_point((0.0, 0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), xi)
    assert x == 1.0 / 10.0 and y == 0.0 and z == 1.0  # u_l M_11 / C_11 forward (east at psi = 0)
    assert stopping_point((0.0, 0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), None) == (0.0, 0.0, 1.0, 0.0)
