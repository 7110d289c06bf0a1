"""The flight loop's safety behaviour against the scripted fake vehicle and a fake clock: opt-in
arming and takeover, the start checks, the floor, the geofence, every error path ending in a hold,
the careful start and the hand-back."""

import numpy as np
import pytest

from flightspec.vehicle import Geofence
from offboard.experiment.trace import Trace
from offboard.flight.safety import SafetyLimits
from offboard.loop import Phase, StopReason
from tests.fakes import APM_GUIDED, PX4_LOITER, PX4_OFFBOARD, PX4_POSCTL
from tests.unit.test_loop import FakeStack, RecordingSink, fly

MOVES = (176, 400, 22)  # DO_SET_MODE, ARM_DISARM, NAV_TAKEOFF


def moving_commands(v):
    return [m for _, m in v.commands if m.command in MOVES]


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_without_arm_nothing_is_sent(flavour):
    result, v, log, _ = fly(flavour, arm=False)
    assert result.reason is StopReason.NOT_ENGAGED and result.exit_code == 6
    assert "--arm was not given" in result.message
    assert not v.setpoints and not moving_commands(v) and not v.armed
    assert len(result.trace) == 0


def _armed_in_posctl(vehicle):
    vehicle.armed = True
    vehicle.custom_mode = PX4_POSCTL


def test_armed_vehicle_refused_without_takeover():
    result, v, log, _ = fly("px4", prepare=_armed_in_posctl)
    assert result.reason is StopReason.NOT_ENGAGED
    assert "already armed in POSCTL" in result.message and "--takeover" in result.message
    assert not v.setpoints and not moving_commands(v)
    assert v.armed and v.custom_mode == PX4_POSCTL


def test_vehicle_in_offboard_refused_without_takeover():
    def prep(vehicle):
        vehicle.custom_mode = PX4_OFFBOARD

    result, v, _, _ = fly("px4", prepare=prep)
    assert result.reason is StopReason.NOT_ENGAGED and "disarmed in OFFBOARD" in result.message
    assert not v.setpoints and not moving_commands(v)


def test_takeover_flies_an_armed_vehicle_without_arming_it():
    result, v, log, _ = fly("px4", prepare=_armed_in_posctl, takeover=True, arm=False)
    assert result.reason is StopReason.COMPLETED, log
    assert not any(m.command == 400 for _, m in v.commands)  # never asked to arm
    assert any("--takeover" in line for line in log)


def test_start_too_far_refused_before_anything_moves():
    result, v, log, _ = fly("px4", start_eta=(50.0, 0.0, 2.0, 0.0))
    assert result.reason is StopReason.NOT_ENGAGED
    assert "50.0 m from the vehicle" in result.message and "--max-start-distance 10" in result.message
    assert not v.setpoints and not moving_commands(v)


def test_start_outside_the_geofence_refused():
    fence = Geofence("box", 10.0, x_m=(-5.0, 5.0), y_m=(-5.0, 5.0))
    result, v, _, _ = fly("px4", start_eta=(6.0, 0.0, 2.0, 0.0), limits=SafetyLimits(geofence=fence))
    assert result.reason is StopReason.NOT_ENGAGED and "outside the geofence" in result.message
    assert not v.setpoints


def test_setpoint_leaving_the_geofence_ends_in_a_hold():
    fence = Geofence("cylinder", 10.0, center_m=(0.0, 0.0), radius_m=3.0)
    stack = FakeStack(law=lambda t, eta, nu: np.array([1.0, 0.0, 0.0, 0.0]))  # forward, out of the fence
    result, v, log, _ = fly("px4", stack=stack, duration=30.0, limits=SafetyLimits(geofence=fence))
    assert result.reason is StopReason.SAFETY_STOP and result.exit_code == 7, log
    assert "geofence" in result.message and "would take the vehicle" in result.message
    assert v.custom_mode == PX4_LOITER and v.armed
    # the command that would cross was never sent: the 1.5 s look-ahead at <= 1 m/s keeps it inside
    assert np.hypot(*v.pos_ned[:2]) < 3.0
    assert not any(m.vx > 0 for t, m in v.setpoints if t > v.setpoints[-1][0] - 0.3)


def test_no_command_descends_below_the_floor():
    dive = FakeStack(law=lambda t, eta, nu: np.array([0.0, 0.0, -5.0, 0.0]))  # full descent
    limits = SafetyLimits(min_altitude_m=1.2)
    result, v, log, _ = fly("px4", stack=dive, duration=6.0, limits=limits)
    assert result.reason is StopReason.COMPLETED, log
    z = result.trace.array("eta")[:, 2]
    # 2 m -> floor at <= (z - 1.2)/1.5 m/s with the fake's 0.15 s lag: stays above, ends near it
    assert z.min() > 1.2 - 0.02 and z[-1] < 1.3
    mu_z = result.trace.array("mu")[:, 2]
    assert np.all(mu_z >= -(z - 1.2) / 1.5 - 1e-9)


def test_low_start_reached_from_the_safe_altitude():
    sink = RecordingSink()
    result, v, log, _ = fly("px4", start_eta=(3.0, 0.0, 1.0, 0.0), takeoff_alt_m=2.5, duration=1.0, sink=sink)
    assert result.reason is StopReason.COMPLETED, log
    climb = [s for s in sink.samples if s.status == "climb" and np.isfinite(s.eta[0])]
    # no sideways motion below 2 m on the way up, and the descent to 1 m only once over the start
    assert all(abs(s.eta[0]) < 0.05 for s in climb if s.eta[2] < 2.0 and s.eta[0] < 1.5)
    far = [s.eta[2] for s in climb if s.eta[0] < 2.5 and s.eta[0] > 0.5]
    assert far and min(far) > 2.0
    eta0 = result.trace.array("eta")[0]
    assert np.linalg.norm(eta0[:3] - [3.0, 0.0, 1.0]) < 0.3


@pytest.mark.parametrize("flavour,hold", [("px4", PX4_LOITER), ("ardupilot", APM_GUIDED)])
def test_exception_in_the_stack_holds_within_one_period(flavour, hold):
    calls = []

    def law(t, eta, nu):
        calls.append(t)
        if len(calls) == 20:
            raise RuntimeError("boom (test)")
        return np.array([0.5, 0.0, 0.0, 0.0])

    result, v, log, clock = fly(flavour, stack=FakeStack(law=law), duration=30.0)
    assert result.reason is StopReason.INTERNAL_ERROR and result.exit_code == 8, log
    assert "RuntimeError: boom (test)" in result.message
    assert any("Traceback" in line for line in log) and any("boom (test)" in line for line in log)
    assert v.custom_mode == hold and v.armed
    t_err = next(float(e.split()[0]) for e in result.events if "error: RuntimeError" in e)
    t_hold = [t for t, m in v.commands if m.command == 176 and t >= t_err - 1e-3]  # events print ms
    if flavour == "px4":
        assert t_hold and t_hold[0] - t_err < 1.0 / 30 + 1e-6, "hold requested in the same period"
    first_zero = next(t for t, m in v.setpoints if t >= t_err - 1e-3)
    assert first_zero - t_err < 2e-3 and all(m.vx == 0 for t, m in v.setpoints if t >= t_err + 1e-3)
    assert len(calls) == 20, "the stack is not called again after the fault"


def test_exception_in_telemetry_and_trace_is_flown_through(tmp_path):
    class BrokenSink:
        def publish(self, sample):
            raise OSError(28, "No space left on device")

        def close(self):
            pass

    result, v, log, _ = fly("px4", sink=BrokenSink(), duration=2.0, trace_spool="/dev/full")
    assert result.reason is StopReason.COMPLETED, log
    assert any("telemetry publishing failed" in line for line in log)
    assert any("cannot write the trace" in line for line in log)
    assert len(result.trace) == pytest.approx(2.0 * 30, abs=2)  # rows kept in memory


def test_trace_spool_on_a_full_disk_keeps_every_row():
    trace = Trace("nominal", 1 / 30, spool="/dev/full")
    step = FakeStack().step(0.0, np.zeros(4), np.zeros(4))
    for k in range(100):
        trace.append(k / 30, np.zeros(4), np.zeros(4), step, None, 1.0)
    trace.close()  # the spool's writer thread has met the full disk
    assert trace.spool_error is not None and len(trace) == 100
    assert trace.array("t")[-1] == pytest.approx(99 / 30)


def test_stale_limit_with_heartbeats_alive_holds():
    marks = {}

    def on_step(t):
        if t >= 1.0 and "paused" not in marks:
            marks["paused"] = clock_ref[0].now()
            vehicle_ref[0].telemetry_paused = True  # heartbeats go on

    clock_ref, vehicle_ref = [], []
    script = lambda c, v, _log: (clock_ref.append(c), vehicle_ref.append(v))
    result, v, log, _ = fly(
        "px4", stack=FakeStack(on_step=on_step), script=script, duration=30.0, limits=SafetyLimits(stale_limit_s=1.5)
    )
    assert result.reason is StopReason.SAFETY_STOP and result.exit_code == 7, log
    assert "telemetry stale" in result.message and "heartbeats still arrive" in result.message
    t_stop = next(float(e.split()[0]) for e in result.events if "stopping: telemetry stale" in e)
    # noticed after 0.3 s, limit 1.5 s after that, and a 1 Hz heartbeat must have come in between
    assert 1.8 <= t_stop - marks["paused"] <= 2.9
    assert v.custom_mode == PX4_LOITER


def test_heartbeat_and_telemetry_both_silent_is_link_loss_not_stale_limit():
    def on_step(t):
        if t >= 1.0:
            vehicle_ref[0].silent = True

    vehicle_ref = []
    result, v, log, _ = fly(
        "px4",
        stack=FakeStack(on_step=on_step),
        duration=30.0,
        script=lambda c, v, _log: vehicle_ref.append(v),
        limits=SafetyLimits(stale_limit_s=1.0),
    )
    assert result.reason is StopReason.LINK_LOST, log


@pytest.mark.parametrize("flavour,result_code", [("px4", 1), ("ardupilot", 4)])
def test_careful_start_retries_a_temporary_arm_refusal(flavour, result_code):
    def prep(vehicle):
        vehicle.reject_next[400] = [result_code, 3]  # PX4 TEMPORARILY_REJECTED, ArduPilot FAILED

    result, v, log, _ = fly(flavour, prepare=prep, duration=1.0)
    assert result.reason is StopReason.COMPLETED, log
    arms = [t for t, m in v.commands if m.command == 400]
    assert len(arms) == 4
    assert np.diff(arms) == pytest.approx([1.0, 2.0, 4.0], abs=0.1)  # backoff 1, 2, 4 s
    assert sum("refused to arm for now" in line for line in log) == 3


def test_careful_start_gives_up_at_the_ready_timeout():
    def prep(vehicle):
        vehicle.reject_next[400] = [1, 1000]

    result, v, log, _ = fly("px4", prepare=prep, ready_timeout_s=8.0)
    assert result.reason is StopReason.REFUSED and "refused to arm" in result.message
    assert not v.armed


def test_careful_start_waits_for_the_prearm_checks():
    def prep(vehicle):
        vehicle.prearm_ok = False

    def script(clock, vehicle, loop):
        clock.at(6.0, lambda: setattr(vehicle, "prearm_ok", True))

    result, v, log, _ = fly("px4", prepare=prep, script=script, duration=1.0)
    assert result.reason is StopReason.COMPLETED, log
    assert any("waiting for the vehicle's pre-arm checks" in line for line in log)
    first_sp = v.setpoints[0][0]
    assert first_sp >= 6.0, "nothing streamed before the vehicle was ready"


def test_interrupt_before_engaging_leaves_the_vehicle_alone():
    def prep(vehicle):
        vehicle.prearm_ok = False

    def script(clock, vehicle, loop):
        clock.at(2.0, loop.request_stop)

    result, v, log, _ = fly("px4", prepare=prep, script=script)
    assert result.reason is StopReason.INTERRUPTED
    assert not v.setpoints and not moving_commands(v)
    assert not any(e.endswith(f"phase {Phase.HOLD.value}") for e in result.events)
