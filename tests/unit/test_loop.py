"""loop: the flight sequence and every safety rule, against a scripted vehicle and a fake clock."""

import math

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.clock import FakeClock
from offboard.config import load_config
from offboard.controllers.approach import ApproachLaw
from offboard.controllers.contract import ControlStackLike
from offboard.controllers.nmpc import Fallback
from offboard.controllers.stack import ControllerKind, ControlStep
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.link.session import VehicleSession
from offboard.loop import FlightLoop, LoopSettings, Phase, StopReason
from offboard.telemetry.sink import NullSink
from tests.conftest import CONFIG
from tests.fakes import APM_GUIDED, APM_LAND, PX4_LAND, PX4_LOITER, PX4_POSCTL, FakeLink, FakeVehicle

MU_MAX = (4.0, 4.0, 5.0, 3.0)
CFG = load_config()
HOVER = load_scenario(CONFIG / "scenarios" / "hover.toml")


class ScriptedClock(FakeClock):
    def __init__(self):
        super().__init__()
        self._events = []

    def at(self, t, fn):
        self._events.append((t, fn))

    def sleep_until(self, t):
        super().sleep_until(t)
        due = [e for e in self._events if e[0] <= self.t]
        self._events = [e for e in self._events if e[0] > self.t]
        for _, fn in due:
            fn()


class FakeStack:
    """The control stack's contract (ControlStackLike); the command comes from `law(t, eta, nu)`."""

    kind = ControllerKind.NOMINAL
    observer = None

    def __init__(self, law=None, on_step=None):
        self.reference = HOVER.reference
        self.law = law or (lambda t, eta, nu: np.zeros(4))
        self.on_step = on_step or (lambda t: None)
        self.steps = []
        self.notified = []
        self.resets = 0

    def reset(self):
        self.resets += 1

    def report(self):
        return {}

    def notify_sent(self, mu, t=None):
        self.notified.append(np.asarray(mu).copy())

    def step(self, t, eta, nu, state_age_s=0.0):
        self.on_step(t)
        self.steps.append(t)
        raw = np.asarray(self.law(t, eta, nu), float)
        mu = np.clip(np.nan_to_num(raw), -np.asarray(MU_MAX), MU_MAX)  # as ControlStack does
        z = np.zeros(4)
        return ControlStep(
            raw if np.any(~np.isfinite(raw)) else mu,
            z,
            z,
            z,
            z,
            np.zeros(0),
            self.reference.sample(t).eta,
            True,
            Fallback.NONE,
            "ok",
            1,
            1.0,
            2.0,
        )


class RecordingSink:
    def __init__(self):
        self.samples = []

    def publish(self, sample):
        self.samples.append(sample)

    def close(self):
        pass


def fly(flavour="px4", stack=None, duration=3.0, script=None, sink=None, prepare=None, limits=None, **settings):
    """One flight against the fake vehicle. `prepare(vehicle)` runs before its first heartbeat,
    `script(clock, vehicle, loop)` before the loop starts; `limits` are the SafetyLimits."""
    clock = ScriptedClock()
    vehicle = FakeVehicle(clock, flavour)
    if prepare:
        prepare(vehicle)
    log = []
    session = VehicleSession(FakeLink(vehicle), clock, log=log.append).open()
    session.wait_for_vehicle(3.0)
    settings.setdefault("arm", True)
    settings.setdefault("start_eta", (0.0, 0.0, 2.0, 0.0))
    settings.setdefault("takeoff_alt_m", 2.0)
    s = LoopSettings(duration_s=duration, **settings)
    approach = ApproachLaw(CFG.vehicle.xi, (0.0, 0.0), CFG.controller.K_o, s.period_s, MU_MAX)
    loop = FlightLoop(
        clock,
        session,
        stack or FakeStack(),
        sink or NullSink(),
        s,
        MU_MAX,
        approach,
        log=log.append,
        safety=SafetyMonitor(limits or SafetyLimits()),
    )
    if script:
        script(clock, vehicle, loop)
    result = loop.run()
    return result, vehicle, log, clock


def sent_setpoints(vehicle):
    return [(t, m) for t, m in vehicle.setpoints]


def test_the_fake_stack_keeps_the_loops_contract():
    # the loop's tests fly this fake: it must be what the loop is told it gets
    assert isinstance(FakeStack(), ControlStackLike)


def test_px4_sequence_stream_offboard_arm_climb_track_loiter():
    sink = RecordingSink()
    result, v, log, clock = fly("px4", sink=sink)
    assert result.reason is StopReason.COMPLETED and result.exit_code == 0, log
    cmds = [(t, m.command, m.param2) for t, m in v.commands if m.command in (176, 400)]
    t_offboard = next(t for t, c, p2 in cmds if c == 176 and p2 == 6)
    t_arm = next(t for t, c, _ in cmds if c == 400)
    first_sp = v.setpoints[0][0]
    assert t_offboard - first_sp > 1.0, "stream setpoints > 1 s before asking for OFFBOARD"
    assert t_arm > t_offboard
    assert all(m.coordinate_frame == 8 and m.type_mask == 1479 for _, m in v.setpoints)
    assert v.custom_mode == PX4_LOITER and v.armed
    # the start was reached and the scenario flown for its duration at 30 Hz
    assert len(result.trace) == pytest.approx(3.0 * 30, abs=2)
    eta0 = result.trace.array("eta")[0]
    assert np.linalg.norm(eta0[:3] - [0, 0, 2]) < 0.25
    assert result.timing["deadline_misses"] == 0 and result.timing["track_steps"] >= 89
    # setpoints stream at the loop rate while tracking (no gaps)
    ts = np.array([t for t, _ in v.setpoints])
    assert np.max(np.diff(ts)) < 0.04
    assert len(sink.samples) == result.timing["loop_steps_all_phases"]
    assert {s.status for s in sink.samples} >= {"stream", "climb", "track", "hold"}


def test_ardupilot_sequence_guided_arm_takeoff_velocity_hold_in_guided():
    result, v, log, clock = fly("ardupilot")
    assert result.reason is StopReason.COMPLETED, log
    order = [(m.command, m.param2) for _, m in v.commands if m.command in (176, 400, 22)]
    # hand-back: no mode change at all (LOITER would descend without a pilot's throttle)
    assert order[0] == (176, 4) and order[1][0] == 400 and order[2][0] == 22 and len(order) == 3
    t_takeoff = next(t for t, m in v.commands if m.command == 22)
    assert v.takeoff_alt == pytest.approx(2.0)
    # no velocity setpoints between NAV_TAKEOFF and reaching the altitude
    after = [t for t, _ in v.setpoints if t > t_takeoff]
    assert after and after[0] - t_takeoff > 1.0
    assert all(m.coordinate_frame == 1 and m.type_mask == 1479 for _, m in v.setpoints)
    assert v.custom_mode == APM_GUIDED and v.armed
    assert any("holding in GUIDED at zero velocity" in line for line in log)
    tail = [m for t, m in v.setpoints if t > v.setpoints[-1][0] - 0.4]
    assert len(tail) >= 10 and all(m.vx == m.vy == m.vz == m.yaw_rate == 0 for m in tail)


@pytest.mark.parametrize("flavour,mode", [("px4", PX4_LAND), ("ardupilot", APM_LAND)])
def test_land_instead_of_hold(flavour, mode):
    result, v, log, _ = fly(flavour, land=True, duration=1.0)
    assert result.reason is StopReason.COMPLETED and v.custom_mode == mode, log
    # --land waits for the disarm: the loop ends on the ground, from 2 m at 1 m/s
    assert not v.armed and -v.pos_ned[2] < 0.05
    assert any("landed and disarmed" in line for line in log)


def test_stale_telemetry_zero_velocity_then_resume():
    gap = {}

    def on_step(t):
        if t >= 1.0 and "start" not in gap:
            gap["start"] = clock_ref[0].now()
            vehicle_ref[0].telemetry_paused = True
            clock_ref[0].at(clock_ref[0].now() + 1.0, lambda: setattr(vehicle_ref[0], "telemetry_paused", False))

    clock_ref, vehicle_ref = [], []

    def script(clock, vehicle, loop):
        clock_ref.append(clock)
        vehicle_ref.append(vehicle)

    stack = FakeStack(law=lambda t, eta, nu: np.array([0.5, 0.0, 0.0, 0.0]), on_step=on_step)
    result, v, log, _ = fly("px4", stack=stack, script=script, duration=4.0)
    assert result.reason is StopReason.COMPLETED, log
    t0 = gap["start"]
    during = [m for t, m in v.setpoints if t0 + 0.34 < t < t0 + 0.95]
    assert during and all(m.vx == 0 and m.vy == 0 and m.vz == 0 and m.yaw_rate == 0 for m in during)
    after = [m for t, m in v.setpoints if t0 + 1.2 < t < t0 + 2.0]
    assert after and all(m.vx == pytest.approx(0.5) for m in after)
    assert any("telemetry stale" in line for line in log) and any("resuming" in line for line in log)
    assert result.timing["stale_steps"] >= 15
    # the stack was told that zero was sent
    assert any(not np.any(n) for n in stack.notified)


def test_heartbeat_loss_stops_non_zero_and_warns_fast():
    marks = {}

    def on_step(t):
        if t >= 1.0 and "dead" not in marks:
            marks["dead"] = clock_ref[0].now()
            vehicle_ref[0].silent = True

    clock_ref, vehicle_ref = [], []
    script = lambda c, v, _log: (clock_ref.append(c), vehicle_ref.append(v))
    result, v, log, clock = fly("px4", stack=FakeStack(on_step=on_step), script=script, duration=30.0)
    assert result.reason is StopReason.LINK_LOST and result.exit_code != 0
    assert "heartbeat lost" in result.message and "fake:vehicle" in result.message
    stale_at = next(float(e.split()[0]) for e in result.events if "telemetry stale" in e)
    assert stale_at - marks["dead"] < 0.4
    lost_at = next(float(e.split()[0]) for e in result.events if "heartbeat lost" in e)
    assert 2.0 < lost_at - marks["dead"] < 3.5
    assert len(result.trace) > 30


def test_vehicle_back_before_heartbeat_timeout_resumes():
    def on_step(t):
        if t >= 1.0 and not vehicle_ref[0].silent and not done:
            done.append(1)
            vehicle_ref[0].silent = True
            clock_ref[0].at(clock_ref[0].now() + 1.5, lambda: setattr(vehicle_ref[0], "silent", False))

    done, clock_ref, vehicle_ref = [], [], []
    script = lambda c, v, _log: (clock_ref.append(c), vehicle_ref.append(v))
    result, v, log, _ = fly("px4", stack=FakeStack(on_step=on_step), script=script, duration=4.0)
    assert result.reason is StopReason.COMPLETED, log
    assert any("resuming" in line for line in log)


def test_pilot_takeover_stops_commanding():
    marks = {}

    def on_step(t):
        if t >= 1.0 and "switched" not in marks:
            marks["switched"] = clock_ref[0].now()
            vehicle_ref[0].set_mode_externally(PX4_POSCTL)

    clock_ref, vehicle_ref = [], []
    script = lambda c, v, _log: (clock_ref.append(c), vehicle_ref.append(v))
    result, v, log, _ = fly("px4", stack=FakeStack(on_step=on_step), script=script, duration=30.0)
    assert result.reason is StopReason.PILOT_TAKEOVER and result.exit_code == 4
    assert "left OFFBOARD (now POSCTL)" in result.message
    last_sp = v.setpoints[-1][0]
    assert last_sp - marks["switched"] < 1.1  # the next heartbeat shows it, then silence
    assert v.custom_mode == PX4_POSCTL  # the companion did not fight the pilot
    assert not any(m.command == 176 for t, m in v.commands if t > marks["switched"])


@pytest.mark.parametrize("bad", [[math.nan, 0, 0, 0], [math.inf, 1, 1, 1], [1e9, -1e9, 1e9, -1e9]])
def test_nothing_non_finite_or_unclamped_is_sent(bad):
    result, v, log, _ = fly("px4", stack=FakeStack(law=lambda t, eta, nu: np.array(bad, float)), duration=1.0)
    vals = np.array([[m.vx, m.vy, m.vz, m.yaw_rate] for _, m in v.setpoints])
    assert np.all(np.isfinite(vals))
    assert np.all(np.abs(vals) <= np.array(MU_MAX) + 1e-6)
    assert np.all(np.isfinite(result.trace.array("mu")))


def test_interrupt_holds_and_keeps_the_trace():
    def on_step(t):
        if t >= 1.0:
            loop_ref[0].request_stop()

    loop_ref = []
    script = lambda c, v, loop: loop_ref.append(loop)
    result, v, log, _ = fly("px4", stack=FakeStack(on_step=on_step), script=script, duration=30.0)
    assert result.reason is StopReason.INTERRUPTED and result.exit_code == 130
    assert v.custom_mode == PX4_LOITER
    assert 28 <= len(result.trace) <= 33
    tail = [m for t, m in v.setpoints][-3:]
    assert all(m.vx == 0 for m in tail)


def test_offboard_refused_is_reported():
    def script(clock, vehicle, loop):
        vehicle.refuse.add(176)

    result, v, log, _ = fly("px4", script=script)
    assert result.reason is StopReason.REFUSED and "refused OFFBOARD" in result.message
    assert not v.armed


def test_real_stack_flies_the_fake_vehicle():
    """The real ControlStack (IPOPT) against the 0.15 s-lag fake: it must hold the hover point."""
    from offboard.config import load_config
    from offboard.controllers import ControlStack

    cfg = load_config()
    stack = ControlStack(ControllerKind.ADAPTIVE_MOD, cfg.vehicle, cfg.controller, HOVER.reference)
    result, v, log, _ = fly("px4", stack=stack, duration=3.0)
    assert result.reason is StopReason.COMPLETED
    eta = result.trace.array("eta")
    # hover point 3 m above the start (2 m -> 5 m): it must be climbing towards it
    assert eta[-1, 2] > eta[0, 2] + 1.0
    assert Phase.TRACK.value in " ".join(result.events)
