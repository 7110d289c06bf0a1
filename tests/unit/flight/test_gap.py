"""A gap in our own loop (the process stalled) on the fake clock: the failsafe the autopilot took
meanwhile is never overridden, and a state buffered meanwhile is as old as the autopilot stamped it."""

import pytest

from offboard.link.codec import TimeSync
from offboard.link.timesync import RoundTrip
from offboard.loop import StopReason
from tests.fakes import PX4_OFFBOARD
from tests.unit.test_loop import FakeStack, fly

PX4_RTL = (4 << 16) | (5 << 24)


def _stall(marks, away_s, mode_during=None, switch_after_s=1.3, drop_after_switch=True):
    """A script: 1 s into TRACK the process stops for `away_s` while it sleeps. The vehicle switches
    to `mode_during` `switch_after_s` into the stall; what it sent before waits in the socket, what
    it sent after the switch is lost (the kernel's buffer overflowed) when `drop_after_switch`."""

    def script(clock, vehicle, loop):
        def stall():
            marks["stall"] = clock.now()
            first = min(switch_after_s, away_s)
            clock.advance(first)
            buffered = vehicle.advance()
            if mode_during is not None:
                vehicle.set_mode_externally(mode_during)
            clock.advance(away_s - first)
            late = vehicle.advance()
            vehicle._injected = buffered + ([] if drop_after_switch else late)
            marks["resumed"] = clock.now()

        def on_step(t):
            if t >= 1.0 and "armed" not in marks:
                marks["armed"] = True
                clock.at(clock.now() + 0.01, stall)

        loop.track.stack.on_step = on_step

    return script


def test_stall_while_the_vehicle_fails_over_to_rtl_sends_nothing_after_it():
    marks = {}
    result, v, log, _ = fly("px4", stack=FakeStack(), script=_stall(marks, 3.0, PX4_RTL), duration=30.0)
    # nothing after the gap: no setpoint (PX4 would leave its failsafe for OFFBOARD), no mode request
    assert not [t for t, _ in v.setpoints if t >= marks["resumed"]]
    assert not [m for t, m in v.commands if t >= marks["resumed"] and m.command == 176]
    assert result.reason is StopReason.PILOT_TAKEOVER and result.exit_code == 4, log
    assert "AUTO.RTL" in result.message and "gap of 3.0" in result.message, result.message
    assert any("no control period for 3.0" in line and "process stalled?" in line for line in log), log
    assert v.custom_mode == PX4_RTL
    gaps = result.timing["gaps"]
    assert gaps["count"] == 1 and gaps["longest_s"] == pytest.approx(3.0, abs=0.05)
    gap = gaps["gaps"][0]
    assert gap["mode_after"] == "AUTO.RTL" and gap["mode_from"] == "HEARTBEAT" and gap["held"]
    # the buffered state is as old as the vehicle stamped it (1.3 s into the stall), not fresh
    assert gap["first_state_timed_by"] == "autopilot" and gap["first_state_age_s"] > 1.5
    assert "autopilot" in gaps["state_timed_by"]


def test_stall_inside_a_period_does_not_send_what_it_computed_before():
    marks = {}

    def script(clock, vehicle, loop):
        def on_step(t):  # the process stops inside the control step, between the read and the send
            if t >= 1.0 and "stall" not in marks:
                marks["stall"] = clock.now()
                clock.advance(1.3)
                buffered = vehicle.advance()
                vehicle.set_mode_externally(PX4_RTL)
                clock.advance(1.7)
                vehicle.advance()
                vehicle._injected = buffered
                marks["resumed"] = clock.now()

        loop.track.stack.on_step = on_step

    result, v, log, _ = fly("px4", stack=FakeStack(), script=script, duration=30.0)
    assert not [t for t, _ in v.setpoints if t >= marks["resumed"]]
    assert result.reason is StopReason.PILOT_TAKEOVER and "AUTO.RTL" in result.message, log
    assert result.timing["gaps"]["longest_s"] == pytest.approx(3.0, abs=0.05)


def test_stall_right_after_the_read_is_a_gap_not_a_lost_link():
    marks = {}

    def script(clock, vehicle, loop):
        update = loop.session.update

        def stalling_update():
            read = update()
            tracking = loop.sequence.phase.value == "track"
            if tracking and "stall" not in marks:  # the process stops between the read and the checks
                marks["stall"] = clock.now()
                clock.advance(1.3)
                buffered = vehicle.advance()
                vehicle.set_mode_externally(PX4_RTL)
                clock.advance(2.0)  # past the heartbeat timeout, counted from the last heartbeat read
                vehicle.advance()
                vehicle._injected = buffered
                marks["resumed"] = clock.now()
            return read

        loop.session.update = stalling_update

    result, v, log, _ = fly("px4", stack=FakeStack(), script=script, duration=30.0)
    assert result.reason is StopReason.PILOT_TAKEOVER and "AUTO.RTL" in result.message, log
    assert not [t for t, _ in v.setpoints if t >= marks["resumed"]]
    assert result.timing["gaps"]["longest_s"] == pytest.approx(3.3, abs=0.05)


def test_short_gap_with_the_vehicle_still_in_offboard_flies_on():
    marks = {}
    script = _stall(marks, 0.2, None, drop_after_switch=False)
    result, v, log, _ = fly("px4", stack=FakeStack(), script=script, duration=3.0)
    assert result.reason is StopReason.COMPLETED, log
    gaps = result.timing["gaps"]
    assert gaps["count"] == 1 and gaps["longest_s"] == pytest.approx(0.2, abs=0.05)
    assert not gaps["gaps"][0]["held"] and gaps["gaps"][0]["outcome"] == "flew on"
    # streaming went on at once: the next setpoint within a period of resuming
    after = [t for t, _ in v.setpoints if t >= marks["resumed"]]
    assert after and after[0] - marks["resumed"] < 0.05


def test_long_gap_waits_for_a_fresh_heartbeat_then_flies_on_in_offboard():
    marks = {}
    script = _stall(marks, 0.8, None, drop_after_switch=False)
    result, v, log, _ = fly("px4", stack=FakeStack(), script=script, duration=3.0)
    assert result.reason is StopReason.COMPLETED, log
    gap = result.timing["gaps"]["gaps"][0]
    assert gap["held"] and gap["mode_after"] == "OFFBOARD" and gap["outcome"] == "flew on"
    # no setpoint between resuming and the heartbeat read after the drain
    known = marks["resumed"] + gap["mode_known_after_s"]
    assert not [t for t, _ in v.setpoints if marks["resumed"] <= t < known - 1e-9]
    assert [t for t, _ in v.setpoints if t >= known]
    assert v.custom_mode != PX4_OFFBOARD  # handed back in a hold at the end


def test_timesync_maps_the_autopilots_boot_clock_onto_ours():
    class Sink:
        def send(self, msg):
            self.ts1 = msg.ts1

    link = Sink()
    rt = RoundTrip(link)
    assert rt.to_local_s(5000) is None  # no answer yet: arrival times are used
    rt.send(10.0)
    # the vehicle booted 100 s before our clock's zero: its clock reads 110.05 s half-way
    rt.on_timesync(TimeSync(10.1, 1, int(110.05e9), link.ts1))
    assert rt.boot_offset_s == pytest.approx(100.0)
    assert rt.to_local_s(109_000) == pytest.approx(9.0)
    # a late answer (buffered while we were stalled) does not replace the sharper one
    rt.send(20.0)
    rt.on_timesync(TimeSync(23.0, 1, int(120.1e9), link.ts1))
    assert rt.boot_offset_s == pytest.approx(100.0)


def test_a_socket_read_in_chunks_is_drained_before_any_heartbeat_counts(monkeypatch):
    """The connection hands at most `max_drain` messages a read: the old OFFBOARD heartbeat deep in
    the buffer must still be read as part of the drain, not taken for a fresh one afterwards."""
    import tests.unit.test_loop as test_loop
    from tests.fakes import FakeLink

    class ChunkedLink(FakeLink):
        max_drain = 10

        def __init__(self, vehicle, url="fake:vehicle"):
            super().__init__(vehicle, url)
            self.pending = []

        def poll(self):
            self.pending += self.vehicle.advance()
            out, self.pending = self.pending[: self.max_drain], self.pending[self.max_drain :]
            return out

    monkeypatch.setattr(test_loop, "FakeLink", ChunkedLink)
    marks = {}
    result, v, log, _ = fly("px4", stack=FakeStack(), script=_stall(marks, 3.0, PX4_RTL), duration=30.0)
    assert not [t for t, _ in v.setpoints if t >= marks["resumed"]]
    assert result.reason is StopReason.PILOT_TAKEOVER and "AUTO.RTL" in result.message, log
