"""The loop with --live: commands before the vehicle is live refused, a land request lands,
the stack reset once (at the start) and the report's `live` block written."""

import numpy as np

from offboard.controllers.approach import ApproachLaw
from offboard.flight.live import CheckLimits, LiveControl, LiveSettings
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.link.session import VehicleSession
from offboard.live.commands import Goal, Land, LiveState
from offboard.loop import FlightLoop, LoopSettings, StopReason
from offboard.telemetry.sink import NullSink
from tests.fakes import APM_LAND, PX4_LAND, FakeLink, FakeVehicle
from tests.unit.flight.test_live_control import FakeInbox, FakeReference
from tests.unit.test_loop import CFG, MU_MAX, FakeStack, ScriptedClock


class ScriptedInbox(FakeInbox):
    """Sends `on_live` once the vehicle says it is live (its first HOLDING state)."""

    def __init__(self, early, on_live):
        super().__init__()
        self.queue = list(early)
        self.on_live = list(on_live)

    def publish_state(self, state, **detail):
        super().publish_state(state, **detail)
        if detail.get("why") == "live":
            self.queue += self.on_live


def fly_live(flavour, inbox, duration=5.0):
    clock = ScriptedClock()
    vehicle = FakeVehicle(clock, flavour)
    log = []
    session = VehicleSession(FakeLink(vehicle), clock, log=log.append).open()
    session.wait_for_vehicle(3.0)
    s = LoopSettings(duration_s=duration, arm=True, start_eta=(0.0, 0.0, 2.0, 0.0), takeoff_alt_m=2.0)
    approach = ApproachLaw(CFG.vehicle.xi, (0.0, 0.0), CFG.controller.K_o, s.period_s, MU_MAX)
    ref = FakeReference(s.start_eta)
    live = LiveControl(ref, inbox, CheckLimits(), LiveSettings(vehicle_id="1"), log.append, speed_m_s=2.0)
    stack = FakeStack()
    loop = FlightLoop(
        clock,
        session,
        stack,
        NullSink(),
        s,
        MU_MAX,
        approach,
        log=log.append,
        safety=SafetyMonitor(SafetyLimits()),
        live=live,
    )
    return loop.run(), vehicle, log, stack, ref


def test_land_request_lands_px4_and_ardupilot():
    for flavour, mode in (("px4", PX4_LAND), ("ardupilot", APM_LAND)):
        inbox = ScriptedInbox([Goal("1", 1, 1.0, 0.0, -2.0)], [Land("1", 2)])
        result, v, log, stack, ref = fly_live(flavour, inbox)
        assert result.reason is StopReason.COMPLETED, log
        assert v.custom_mode == mode and not v.armed, log
        assert "landing on request" in result.message
        early, land = inbox.acks
        assert not early.accepted and early.refusal.kind == "not_flying"  # during the approach
        assert land.accepted and land.kind == "land"
        assert ref.calls == []
        assert inbox.states[-1][0] is LiveState.LANDING
        assert stack.resets == 1
        live = result.timing["live"]
        assert live["accepted"] == {"land": 1} and live["refused"] == {"not_flying": 1}


def test_goal_flown_until_the_duration_and_the_stack_never_reset_between_goals():
    goals = [Goal("1", 1, 1.0, 0.0, -2.0), Goal("1", 2, 1.0, 1.0, -2.0)]
    inbox = ScriptedInbox([], goals)
    result, v, log, stack, ref = fly_live("px4", inbox, duration=3.0)
    assert result.reason is StopReason.COMPLETED and v.armed, log
    assert [c[0] for c in ref.calls] == ["goto", "goto"]
    np.testing.assert_allclose(ref.calls[-1][2][:3], [1.0, 1.0, 2.0])
    assert stack.resets == 1
    assert result.timing["live"]["accepted"] == {"goal": 2}
    assert any("live: goal seq 1 replaced" in line for line in log)
