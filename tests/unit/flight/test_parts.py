"""The flight loop's parts on their own: the phase transitions, the setpoint boundary, the
takeover verdict, the recorder's failure handling and the event log's pacing."""

import math

import numpy as np
import pytest

from offboard.clock import FakeClock
from offboard.flight.events import EventLog
from offboard.flight.output import Output
from offboard.flight.recorder import Recorder
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.flight.sequence import STOPPED, TRANSITIONS, Phase, PhaseStep, Sequence
from offboard.flight.settings import LoopSettings
from offboard.flight.stats import FlightStats
from offboard.link.codec import VehicleState
from offboard.link.session import Autopilot
from tests.fakes import PX4_POSCTL
from tests.unit.test_loop import FakeStack, fly


def _phases(events):
    return [Phase(e.split()[-1]) for e in events if e.split()[1] == "phase"]


def _armed_in_posctl(vehicle):
    vehicle.armed = True
    vehicle.custom_mode = PX4_POSCTL


@pytest.mark.parametrize(
    "flavour,kw",
    [
        ("px4", {}),
        ("ardupilot", {}),
        ("px4", {"land": True, "duration": 1.0}),
        ("px4", {"prepare": _armed_in_posctl, "takeover": True, "arm": False}),
        ("px4", {"stack": FakeStack(law=lambda t, eta, nu: np.array([math.nan, 0, 0, 0]))}),
    ],
)
def test_every_transition_is_in_the_table(flavour, kw):
    result, _, log, _ = fly(flavour, **kw)
    phases = _phases(result.events)
    assert phases[0] is Phase.PREFLIGHT and phases[-1] is Phase.DONE, log
    for a, b in zip(phases, phases[1:]):
        assert b in TRANSITIONS[a] or b in STOPPED, f"{a.value} -> {b.value}"


def test_sequence_needs_a_step_for_every_phase():
    seq = Sequence(FakeClock(), None, None, EventLog(FakeClock()), None)
    with pytest.raises(ValueError, match="hold"):
        seq.install({p: PhaseStep() for p in Phase if p is not Phase.HOLD})


class _Session:
    autopilot = Autopilot.PX4

    def __init__(self):
        self.sent = []

    def send_setpoint(self, sp):
        self.sent.append(sp)


def _state(eta, nu=(0.0, 0.0, 0.0, 0.0), t_s=0.0):
    return VehicleState(np.asarray(eta, float), np.asarray(nu, float), t_s, t_s)


def test_output_clamps_replaces_non_finite_and_keeps_the_floor():
    log = []
    clock = FakeClock(1.0)
    out = Output(_Session(), clock, (1.0, 1.0, 1.0, 1.0), 1.0, SafetyMonitor(SafetyLimits()), log.append)
    assert not out.touched and math.isinf(out.sent_age_s)
    out.send([5.0, -5.0, 0.5, 0.0], _state([0, 0, 2, 0], t_s=0.75))
    assert out.touched and out.last_mu.tolist() == [1.0, -1.0, 0.5, 0.0]
    assert out.sent_age_s == pytest.approx(0.25)
    out.send([math.nan, 0.0, 0.0, 0.0], None)
    assert out.last_mu.tolist() == [0.0] * 4 and len(log) == 1 and "non-finite" in log[0]
    # 0.5 m above the 0.5 m floor, 1.5 s look-ahead: no faster descent than 1/3 m/s
    _, breach = out.command([0.0, 0.0, -1.0, 0.0], _state([0, 0, 1.0, 0]))
    assert breach is None and out.last_mu[2] == pytest.approx(-1.0 / 3.0)
    out.new_period()
    assert math.isinf(out.sent_age_s)


def test_takeover_verdict():
    v = SafetyMonitor.takeover_verdict
    assert v("OFFBOARD", "OFFBOARD", True, True) is None
    assert v("OFFBOARD", "OFFBOARD", False, False) is None  # not armed yet: still arming
    assert v("POSCTL", "OFFBOARD", True, True) == "vehicle left OFFBOARD (now POSCTL)"
    assert v("GUIDED", "GUIDED", False, True) == "vehicle disarmed"


def test_recorder_stops_publishing_after_a_failing_sink():
    class Broken:
        calls = 0

        def publish(self, sample):
            Broken.calls += 1
            raise OSError("pipe closed")

    log = []
    rec = Recorder(LoopSettings(), "nominal", Broken(), FlightStats(30.0), log.append)
    fields = dict(
        t_s=0.0,
        state=None,
        step=None,
        mu_sent=np.zeros(4),
        loop_ms=1.0,
        age_s=math.inf,
        status="preflight",
        mode="POSCTL",
        armed=False,
    )
    rec.publish(lambda: fields)
    rec.publish(lambda: fields)
    assert Broken.calls == 1 and not rec.publishing
    assert len(log) == 1 and "telemetry publishing failed" in log[0]
    assert len(rec.close()) == 0


def test_event_log_paces_progress_and_survives_a_failing_log():
    clock = FakeClock()

    def broken(text):
        raise BrokenPipeError

    events = EventLog(clock, broken)
    for k in range(10):
        clock.t = k * 0.5
        events.progress(clock.t, f"p{k}")
    assert [e.split()[-1] for e in events.events] == ["p0", "p4", "p8"]
    events.progress_from(10.0)
    events.progress(9.5, "early")
    events.progress(10.0, "due")
    assert events.events[-1].endswith("due") and not any("early" in e for e in events.events)
