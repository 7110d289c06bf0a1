"""codec: messages survive MAVLink 2 packing both ways; decoding gives model-frame state."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.frames import VelocitySetpoint, setpoint_body_ned_from_mu
from offboard.link import codec
from tests.fakes import mavlink, wire

speed = st.floats(-10, 10, allow_nan=False, width=32)


@given(speed, speed, speed, speed)
def test_setpoint_round_trip_on_the_wire(vx, vy, vz, rate):
    sp = VelocitySetpoint(8, 1479, vx, vy, vz, rate)
    back = codec.parse_setpoint(wire(codec.build_setpoint(sp, 1, 1, 1234), 1, 191))
    assert (back.coordinate_frame, back.type_mask) == (8, 1479)
    # float32 on the wire: 1e-6 relative
    np.testing.assert_allclose(back.values, sp.values, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_setpoint_is_refused(bad):
    with pytest.raises(ValueError):
        codec.build_setpoint(VelocitySetpoint(8, 1479, 0.0, bad, 0.0, 0.0), 1, 1, 0)


def test_heartbeat_identifies_the_companion():
    hb = wire(codec.build_heartbeat(), 1, 191)
    assert (hb.type, hb.autopilot) == (18, 8)
    assert hb.get_srcComponent() == 191
    decoded = codec.decode(hb, 2.0)
    assert not decoded.is_vehicle


def test_command_long_pads_with_zero_and_refuses_nan():
    m = wire(codec.build_command_long(1, 1, 400, (1.0,)), 1, 191)
    assert m.param1 == 1.0 and all(getattr(m, f"param{i}") == 0.0 for i in range(2, 8))
    with pytest.raises(ValueError):
        codec.build_command_long(1, 1, 400, (0.0,) * 8)
    with pytest.raises(ValueError, match="MAV_CMD_SET_MESSAGE_INTERVAL param3"):
        codec.build_command_long(1, 1, 511, (32.0, 20000.0, math.nan))
    with pytest.raises(ValueError, match="param4"):  # ArduPilot computes with a takeoff yaw
        codec.build_command_long(1, 1, 22, (0, 0, 0, math.nan, 0, 0, 2.0), autopilot="ardupilot")
    m = wire(codec.build_command_long(1, 1, 22, (0, 0, 0, math.nan, 0, 0, 2.0), autopilot="px4"), 1, 191)
    assert math.isnan(m.param4) and m.param7 == 2.0  # PX4: NaN yaw = keep the heading


def test_crc_extra_matches_pymavlink_for_known_messages():
    """The CRC_EXTRA computation used for EVENT / CURRENT_MODE, checked on messages pymavlink knows
    (fields in wire order, base fields only)."""
    known = {
        mavlink.MAVLink_heartbeat_message: [
            ("uint32_t", "custom_mode", 0),
            ("uint8_t", "type", 0),
            ("uint8_t", "autopilot", 0),
            ("uint8_t", "base_mode", 0),
            ("uint8_t", "system_status", 0),
            ("uint8_t", "mavlink_version", 0),
        ],
        mavlink.MAVLink_statustext_message: [("uint8_t", "severity", 0), ("char", "text", 50)],
        mavlink.MAVLink_timesync_message: [("int64_t", "tc1", 0), ("int64_t", "ts1", 0)],
        mavlink.MAVLink_command_long_message: [("float", f"param{i}", 0) for i in range(1, 8)]
        + [
            ("uint16_t", "command", 0),
            ("uint8_t", "target_system", 0),
            ("uint8_t", "target_component", 0),
            ("uint8_t", "confirmation", 0),
        ],
    }
    for cls, fields in known.items():
        assert codec.crc_extra(cls.msgname, fields) == cls.crc_extra, cls.msgname
    assert codec.EXTRA_CRC == {410: 160, 436: 193}  # EVENT, CURRENT_MODE as published in common.xml


def test_decode_vehicle_heartbeat_armed_offboard():
    msg = wire(mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3), 1, 1)
    hb = codec.decode(msg, 5.0)
    assert hb.is_vehicle and hb.armed and hb.custom_mode == 6 << 16 and hb.t_s == 5.0


def test_vehicle_state_from_telemetry():
    pos = codec.decode(wire(mavlink.MAVLink_local_position_ned_message(10, 1.0, 2.0, -3.0, 0.5, 0.0, -0.2), 1, 1), 1.0)
    att = codec.decode(wire(mavlink.MAVLink_attitude_message(10, 0, 0, 0.0, 0, 0, 0.1), 1, 1), 1.1)
    st = codec.vehicle_state(pos, att)
    np.testing.assert_allclose(st.eta, [2.0, 1.0, 3.0, math.pi / 2], atol=1e-6)
    np.testing.assert_allclose(st.nu, [0.5, 0.0, 0.2, -0.1], atol=1e-6)
    assert st.t_s == 1.0 and math.isclose(st.age_s(1.5), 0.5) and st.finite


def test_ignored_types_decode_to_none():
    assert codec.decode(wire(mavlink.MAVLink_system_time_message(0, 0), 1, 1), 0.0) is None


def test_px4_body_setpoint_encodes_like_mavsdk_set_velocity_body():
    sp = setpoint_body_ned_from_mu([1.0, 0.0, 0.0, 0.0])
    m = wire(codec.build_setpoint(sp, 1, 1, 0), 1, 191)
    assert m.coordinate_frame == 8 and m.type_mask == 0x05C7
