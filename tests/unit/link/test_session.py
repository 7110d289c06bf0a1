"""session: vehicle discovery, command retry, mode confirmed by heartbeat, mode tables."""

import pytest

from offboard.clock import FakeClock
from offboard.link.session import Autopilot, RequestState, VehicleNotFound, VehicleSession, px4_custom_mode
from tests.fakes import APM_GUIDED, PX4_LOITER, PX4_OFFBOARD, FakeLink, FakeVehicle, mavlink


def run_for(session, clock, seconds, dt=1 / 30):
    end = clock.now() + seconds
    while clock.now() < end:
        clock.advance(dt)
        session.update()


def make(flavour="px4", **kw):
    clock = FakeClock()
    vehicle = FakeVehicle(clock, flavour)
    session = VehicleSession(FakeLink(vehicle), clock, **kw).open()
    return clock, vehicle, session


def test_mode_tables():
    assert px4_custom_mode(6) == 0x00060000 and px4_custom_mode(4, 3) == 0x03040000
    assert Autopilot.PX4.mode_name(0x03040000) == "AUTO.LOITER"
    assert Autopilot.PX4.mode_name(0x00060000) == "OFFBOARD"
    assert Autopilot.ARDUPILOT.mode_name(4) == "GUIDED" and Autopilot.ARDUPILOT.mode_name(5) == "LOITER"
    assert Autopilot.PX4.set_mode_params("AUTO.LOITER", armed=True) == (129.0, 4.0, 3.0)
    assert Autopilot.ARDUPILOT.set_mode_params("GUIDED", armed=False) == (1.0, 4.0, 0.0)
    with pytest.raises(ValueError):
        Autopilot.PX4.set_mode_params("GUIDED", armed=False)


def test_finds_vehicle_and_autopilot():
    clock, vehicle, session = make("ardupilot")
    hb = session.wait_for_vehicle(5.0)
    assert session.autopilot is Autopilot.ARDUPILOT and hb.sysid == 1 and session.target_component == 1
    assert vehicle.heartbeats_from_companion, "the companion must send its own heartbeat"


def test_no_vehicle_message_names_url_and_what_was_heard():
    clock, vehicle, session = make("px4", autopilot=Autopilot.ARDUPILOT)
    with pytest.raises(VehicleNotFound) as err:
        session.wait_for_vehicle(2.0)
    text = str(err.value)
    assert "fake:vehicle" in text and "ardupilot" in text and "HEARTBEAT from 1/1" in text


def test_silent_link_says_nothing_heard():
    clock, vehicle, session = make()
    vehicle.silent = True
    with pytest.raises(VehicleNotFound, match="heard: nothing"):
        session.wait_for_vehicle(1.5)
    assert clock.now() == pytest.approx(1.5, abs=0.05)


def test_command_retried_three_times_then_failed():
    clock, vehicle, session = make()
    session.wait_for_vehicle(3.0)
    vehicle.no_ack.add(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    req = session.arm()
    run_for(session, clock, 2.0)
    arms = [m for _, m in vehicle.commands if m.command == 400]
    assert len(arms) == 3 and [m.confirmation for m in arms] == [0, 1, 2]
    times = [t for t, m in vehicle.commands if m.command == 400]
    assert times[1] - times[0] == pytest.approx(0.5, abs=0.05)
    assert req.state is RequestState.FAILED and "no COMMAND_ACK after 3 tries" in req.detail


def test_denied_command():
    clock, vehicle, session = make()
    session.wait_for_vehicle(3.0)
    vehicle.refuse.add(400)
    req = session.arm()
    run_for(session, clock, 0.2)
    assert req.state is RequestState.FAILED and req.detail == "MAV_RESULT_DENIED"


def test_mode_is_confirmed_by_heartbeat_not_ack():
    clock, vehicle, session = make("ardupilot")
    session.wait_for_vehicle(3.0)
    vehicle.ignore_modes = True
    req = session.set_mode("GUIDED")
    run_for(session, clock, 0.3)
    assert req.command.state is RequestState.DONE  # ACK accepted...
    assert req.pending  # ...but not confirmed
    run_for(session, clock, 5.0)
    assert req.state is RequestState.FAILED and "not shown by the heartbeat" in req.detail

    vehicle.ignore_modes = False
    req = session.set_mode("GUIDED")
    run_for(session, clock, 1.2)
    assert req.state is RequestState.DONE and session.mode == "GUIDED"
    assert vehicle.custom_mode == APM_GUIDED


def test_px4_offboard_refused_without_stream_then_loiter():
    clock, vehicle, session = make()
    session.wait_for_vehicle(3.0)
    req = session.set_mode("OFFBOARD")
    run_for(session, clock, 0.3)
    assert req.state is RequestState.FAILED and "refused" in req.detail
    req = session.set_mode("AUTO.LOITER")
    run_for(session, clock, 1.2)
    assert req.state is RequestState.DONE and vehicle.custom_mode == PX4_LOITER
    assert PX4_OFFBOARD == 6 << 16


def test_state_needs_both_position_and_attitude():
    clock, vehicle, session = make()
    vehicle.telemetry_paused = True
    session.wait_for_vehicle(3.0)
    assert session.vehicle_state() is None
    vehicle.telemetry_paused = False
    run_for(session, clock, 0.1)
    st = session.vehicle_state()
    assert st is not None and st.age_s(clock.now()) < 0.05
