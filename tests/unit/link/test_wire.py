"""Wire correctness on both autopilots and link trust, on the fake vehicle:
every command finite where the autopilot computes with it, streams requested and verified with the
REQUEST_DATA_STREAM fallback, modes from CURRENT_MODE, PX4 events as text, TIMESYNC round trips,
ACKs and heartbeats that must not count, another companion heard."""

import math
import struct

import pytest
from pymavlink.generator.mavcrc import x25crc

from offboard.clock import FakeClock
from offboard.link import codec
from offboard.link.session import (
    ARDUPILOT_COPTER_MODES,
    PX4_MODES,
    Autopilot,
    LinkConflict,
    RequestState,
    StreamError,
    VehicleNotFound,
    VehicleSession,
)
from tests.fakes import PX4_LOITER, PX4_OFFBOARD, FakeLink, FakeVehicle, mavlink

LPN, ATT = codec.MSG_ID_LOCAL_POSITION_NED, codec.MSG_ID_ATTITUDE


def make(flavour="px4", **vehicle_kw):
    clock = FakeClock()
    vehicle = FakeVehicle(clock, flavour)
    for k, v in vehicle_kw.items():
        setattr(vehicle, k, v)
    session = VehicleSession(FakeLink(vehicle), clock).open()
    return clock, vehicle, session


def run_for(session, clock, seconds, dt=1 / 30):
    end = clock.now() + seconds
    while clock.now() < end:
        clock.advance(dt)
        session.update()


def extra_frame(msg_id: int, payload: bytes, sysid: int = 1, compid: int = 1) -> bytes:
    """A MAVLink 2 frame of a message pymavlink does not know, built by hand (trailing zeros trimmed)."""
    payload = payload.rstrip(b"\0") or b"\0"
    head = bytes([0xFD, len(payload), 0, 0, 0, sysid, compid, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
    crc = x25crc(head[1:] + payload + bytes([codec.EXTRA_CRC[msg_id]])).crc
    return head + payload + crc.to_bytes(2, "little")


class Raw:
    """What pymavlink hands over for an id it does not know: UNKNOWN_<id> with the raw frame."""

    def __init__(self, frame: bytes):
        self.data = bytearray(frame)
        self._type = f"UNKNOWN_{frame[7] | frame[8] << 8}"

    def get_type(self):
        return self._type

    def get_srcSystem(self):
        return 0

    def get_srcComponent(self):
        return 0

    def get_msgId(self):
        return -1


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_every_command_we_send_is_finite_where_the_autopilot_computes(flavour):
    clock, vehicle, session = make(flavour)
    session.wait_for_vehicle(3.0)
    session.start_streams({LPN: 50.0, ATT: 50.0})
    session.measure_round_trip(samples=3)
    modes = PX4_MODES if flavour == "px4" else ARDUPILOT_COPTER_MODES
    for name in modes:
        session.set_mode(name)
        run_for(session, clock, 0.05)
    session.arm()
    session.takeoff(2.5)
    session.request_message_interval(LPN, 30.0)
    run_for(session, clock, 0.3)
    sent = {m.command for _, m in vehicle.commands}
    assert {400, 176, 22, 511} <= sent
    assert not vehicle.aborted, "ArduPilot SITL would have aborted on a NaN"
    for _, m in vehicle.commands:
        allowed = codec.NAN_MEANS_UNCHANGED.get((flavour, m.command), frozenset())
        for i in range(1, 8):
            v = getattr(m, f"param{i}")
            assert math.isfinite(v) or i in allowed, f"{codec.command_name(m.command)} param{i} = {v} ({flavour})"
    interval = next(m for _, m in vehicle.commands if m.command == 511)
    assert (interval.param1, interval.param2, interval.param3) == (LPN, 20000.0, 0.0)


def test_streams_verified_at_the_requested_rate():
    clock, vehicle, session = make("px4")
    session.wait_for_vehicle(3.0)
    checks = session.start_streams({LPN: 50.0, ATT: 50.0})
    for c in checks.values():
        assert c.ok and c.how == "SET_MESSAGE_INTERVAL"
        assert c.measured_hz == pytest.approx(50.0, abs=2.0)  # the fake streams at exactly 50 Hz


def test_ardupilot_denied_interval_falls_back_to_request_data_stream():
    clock, vehicle, session = make("ardupilot", streams_need_request=True)
    vehicle.refuse.add(codec.MAV_CMD_SET_MESSAGE_INTERVAL)
    session.wait_for_vehicle(3.0)
    assert session.vehicle_state() is None  # Copter's stream rates start at 0
    checks = session.start_streams({LPN: 50.0, ATT: 50.0})
    assert vehicle.data_streams == {mavlink.MAV_DATA_STREAM_POSITION: 50, mavlink.MAV_DATA_STREAM_EXTRA1: 50}
    for c in checks.values():
        assert c.ok and c.how == "REQUEST_DATA_STREAM" and "DENIED" in c.interval_result
    assert session.vehicle_state() is not None


def test_stream_that_never_arrives_is_an_error_naming_the_message():
    clock, vehicle, session = make("ardupilot", streams_need_request=True)
    vehicle.refuse.add(codec.MAV_CMD_SET_MESSAGE_INTERVAL)
    vehicle.telemetry_paused = True
    session.wait_for_vehicle(3.0)
    with pytest.raises(StreamError) as err:
        session.start_streams({LPN: 50.0, ATT: 50.0}, timeout_s=3.0)
    text = str(err.value)
    assert "LOCAL_POSITION_NED" in text and "ATTITUDE" in text and "DENIED" in text and "REQUEST_DATA_STREAM" in text
    assert clock.now() == pytest.approx(3.0, abs=0.1)  # the stream timeout, not a silent wait


def test_event_decoded_to_px4_text_and_unknown_event_kept_by_id():
    args = struct.pack("<B", 6)  # arm_disarm_reason: landing
    payload = struct.pack("<IIHBBB", 1 << 24 | 16017271, 1234, 7, 0, 0, 6) + args.ljust(40, b"\0")
    text = codec.decode(Raw(extra_frame(410, payload)), 1.0)
    assert text.text == "Disarmed by landing" and text.severity == 6 and text.sysid == 1
    failsafe = struct.pack("<IIHBBB", 1 << 24 | 14605264, 0, 8, 0, 0, 4) + struct.pack("<IB", 0, 6).ljust(40, b"\0")
    assert codec.decode(Raw(extra_frame(410, failsafe)), 1.0).text == "Failsafe activated: switching to RTL"
    other = struct.pack("<IIHBBB", 1 << 24 | 42, 0, 9, 0, 0, 4) + b"\x05".ljust(40, b"\0")
    assert codec.decode(Raw(extra_frame(410, other)), 1.0).text == "event 1/42 args 05"
    corrupt = bytearray(extra_frame(410, payload))
    corrupt[12] ^= 0xFF
    assert codec.decode(Raw(bytes(corrupt)), 1.0) is None  # bad CRC: dropped, not shown


def test_mode_confirmed_from_current_mode_before_the_heartbeat():
    clock, vehicle, session = make("px4")
    vehicle.ignore_modes = True  # PX4: ACCEPTED, mode not taken
    session.wait_for_vehicle(3.0)
    req = session.set_mode("AUTO.LOITER")
    run_for(session, clock, 0.1)
    assert req.command.state is RequestState.DONE and req.pending  # the ACK alone is not enough
    vehicle._injected.append(Raw(extra_frame(436, struct.pack("<IIB", PX4_LOITER, PX4_LOITER, 0))))
    run_for(session, clock, 0.05)
    assert req.state is RequestState.DONE and "CURRENT_MODE" in req.detail and session.mode == "AUTO.LOITER"


def test_accepted_mode_that_never_shows_fails():
    clock, vehicle, session = make("px4")
    vehicle.ignore_modes = True
    session.wait_for_vehicle(3.0)
    req = session.set_mode("AUTO.LOITER")
    run_for(session, clock, 6.0)
    assert req.state is RequestState.FAILED and "not shown" in req.detail


def test_two_acks_for_one_mode_request_settle_it_once():
    clock, vehicle, session = make("px4")
    session.wait_for_vehicle(3.0)
    run_for(session, clock, 0.2)
    req = session.set_mode("OFFBOARD")  # refused: no setpoints streamed
    vehicle._outbox.append(mavlink.MAVLink_command_ack_message(176, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191))
    run_for(session, clock, 0.1)
    assert req.state is RequestState.FAILED
    assert [m.command for _, m in vehicle.commands].count(176) == 1  # not resent


def test_ack_addressed_elsewhere_or_from_another_component_is_ignored():
    clock, vehicle, session = make("px4")
    vehicle.no_ack.add(400)
    session.wait_for_vehicle(3.0)
    req = session.arm()
    vehicle._outbox.append(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 7, 191))  # to system 7
    vehicle.inject(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 1, 191), 1, 154)  # from a gimbal
    run_for(session, clock, 0.1)
    assert req.pending and session.ignored_acks == 1  # the gimbal's is not the autopilot's at all
    vehicle._outbox.append(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 1, 191))
    run_for(session, clock, 0.1)
    assert req.state is RequestState.DONE


def test_unsigned_heartbeat_does_not_count_on_a_signed_link():
    clock, vehicle, session = make("px4")
    session.connection.signing_key = bytes(32)  # the fake's heartbeats arrive unsigned
    with pytest.raises(VehicleNotFound, match="unsigned vehicle heartbeats ignored"):
        session.wait_for_vehicle(2.5)
    assert session.target_system is None and session.ignored_unsigned_heartbeats >= 2


def test_another_companion_heartbeat_is_refused_before_commanding():
    clock, vehicle, session = make("px4")
    session.wait_for_vehicle(3.0)
    other = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
    )
    vehicle.inject(other, 1, 196)
    with pytest.raises(LinkConflict, match="1/196"):
        session.listen_for_companions(1.2)
    assert not vehicle.commands
    # a ground station is not a companion
    clock, vehicle, session = make("px4")
    session.wait_for_vehicle(3.0)
    gcs = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    vehicle.inject(gcs, 255, 190)
    session.listen_for_companions(1.2)
    assert not session.other_companions


def test_timesync_round_trip_measured():
    clock, vehicle, session = make("px4")
    session.wait_for_vehicle(3.0)
    rtt = session.measure_round_trip(samples=5, poll_s=0.004)
    # the fake answers within the same poll, at the same fake-clock time
    assert rtt == 0.0 and len(session.rtt_samples_s) == 5
    # a TIMESYNC not answering one of ours (the vehicle's own request, or a stray echo) is no sample
    vehicle._outbox.append(mavlink.MAVLink_timesync_message(0, 123))
    vehicle._outbox.append(mavlink.MAVLink_timesync_message(5, 999))
    run_for(session, clock, 0.05)
    assert len(session.rtt_samples_s) == 5


def test_session_uses_the_heartbeats_sysid():
    clock = FakeClock()
    vehicle = FakeVehicle(clock, "px4", sysid=4)  # PX4 instance 3
    session = VehicleSession(FakeLink(vehicle), clock).open()
    session.wait_for_vehicle(3.0)
    assert session.target_system == 4 and session.autopilot is Autopilot.PX4
    session.start_streams({LPN: 50.0})
    assert all(m.target_system == 4 for _, m in vehicle.commands)
    assert PX4_OFFBOARD != PX4_LOITER


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_stop_message_asks_for_interval_minus_one_on_our_link(flavour):
    """--quiet-streams: SET_MESSAGE_INTERVAL(msg, -1, 0) per unread stream (-1 stops it; param3 0:
    the requester's link only), finite params for both autopilots."""
    clock, vehicle, session = make(flavour)
    session.wait_for_vehicle(3.0)
    for msg_id in codec.UNREAD_STREAMS:
        session.stop_message(msg_id)
    run_for(session, clock, 0.3)
    stops = [m for _, m in vehicle.commands if m.command == 511]
    assert sorted(m.param1 for m in stops) == sorted(float(i) for i in codec.UNREAD_STREAMS)
    assert all((m.param2, m.param3) == (-1.0, 0.0) for m in stops)
    # none of them is a message the companion reads
    assert not {codec.MSG_ID_LOCAL_POSITION_NED, codec.MSG_ID_ATTITUDE, codec.MSG_ID_TIMESYNC} & set(
        codec.UNREAD_STREAMS
    )
