"""The scenario clock contract between the companion and sitl-plant (they never import each other)."""

import math

import pytest

from offboard.link import codec
from sitl_plant import loop as plant_loop
from tests.unit.test_loop import fly


def test_the_two_programs_agree_on_the_message():
    assert codec.SCENARIO_TIME_NAME == plant_loop.SCENARIO_TIME_NAME
    msg = codec.build_scenario_time(2.5, 1234)
    assert msg.get_type() == "NAMED_VALUE_FLOAT" and msg.name == "scn_t" and msg.value == 2.5
    for bad in (math.nan, -1.0, math.inf):
        with pytest.raises(ValueError):
            codec.build_scenario_time(bad, 0)


def test_the_companion_announces_t0_when_tracking_starts_then_once_a_second():
    grab = {}
    result, vehicle, log, clock = fly("px4", duration=3.5, script=lambda c, v, loop: grab.update(loop=loop))
    sent = grab["loop"].session.connection.sent
    kinds = [m.get_type() for m in sent]
    announced = [m.value for m in sent if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "scn_t"]
    assert announced[0] == 0.0 and len(announced) == 4  # t = 0, 1, 2, 3 s of a 3.5 s flight
    assert announced[1:] == pytest.approx([1.0, 2.0, 3.0], abs=0.04)  # the 30 Hz loop's step
    # t = 0 goes out in the period tracking starts, before that period's setpoint
    first = kinds.index("NAMED_VALUE_FLOAT")
    assert "SET_POSITION_TARGET_LOCAL_NED" in kinds[first : first + 2]


def test_ardupilot_commands_carry_zeros_not_nan():
    result, vehicle, log, clock = fly("ardupilot", duration=1.0)
    assert vehicle.commands
    for _, m in vehicle.commands:
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        assert all(math.isfinite(p) for p in params), (m.command, params)
