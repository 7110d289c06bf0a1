"""flight/live.py: commands checked, applied to the reference, acknowledged; state and timeouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightspec.vehicle import Geofence
from offboard.flight.live import CheckLimits, LiveControl, LiveSettings, goal_eta_enu
from offboard.live.commands import Goal, Hold, Land, LiveState, Refusal, Trajectory, TrajectoryPoint


class FakeReference:
    """A reference that reaches a goal `travel_s` after it was asked, and records what it was asked."""

    def __init__(self, eta0, travel_s=2.0):
        self.target = np.asarray(eta0, float)
        self.until_s = -math.inf
        self.travel_s = travel_s
        self.calls: list[tuple] = []
        self.too_fast: str | None = None

    def goto(self, t_s, target, speed_m_s=None):
        self.calls.append(("goto", t_s, np.asarray(target).copy(), speed_m_s))
        self.target = np.asarray(target, float)
        self.until_s = t_s + self.travel_s
        return self.until_s

    def follow(self, t_s, knots, etas):
        self.calls.append(("follow", t_s, np.asarray(knots).copy()))
        self.target = np.asarray(etas[-1], float)
        self.until_s = t_s + float(knots[-1])
        return self.until_s

    def hold(self, t_s):
        self.calls.append(("hold", t_s))
        self.until_s = min(self.until_s, t_s + 0.5)
        return t_s + 0.5

    def moving(self, t_s):
        return t_s < self.until_s

    def target_eta_enu(self):
        return self.target

    def check(self, t_s, target, speed_m_s=None):
        return self.too_fast


class FakeInbox:
    def __init__(self):
        self.queue: list = []
        self.acks: list = []
        self.states: list = []

    def poll(self):
        out, self.queue = self.queue, []
        return out

    def ack(self, ack):
        self.acks.append(ack)

    def publish_state(self, state, **detail):
        self.states.append((state, detail))


FENCE = Geofence(kind="box", z_max_m=10.0, x_m=(-20.0, 20.0), y_m=(-20.0, 20.0))


def make(timeout_s=None, travel_s=2.0):
    ref = FakeReference([0.0, 0.0, 3.0, 0.0], travel_s)
    inbox = FakeInbox()
    lines: list[str] = []
    ctl = LiveControl(
        ref,
        inbox,
        CheckLimits(min_altitude_m=1.0, geofence=FENCE),
        LiveSettings(vehicle_id="1", timeout_s=timeout_s, tolerance_m=0.1, settle_s=1.0),
        lines.append,
        speed_m_s=2.0,
    )
    ctl.begin(0.0)
    return ctl, ref, inbox, lines


def fly(ctl, t0, t1, eta, dt=1 / 30):
    """Periods from t0 to t1 with the vehicle at eta; -> the land flag of the last."""
    land = False
    t = t0
    while t < t1 and not land:
        land = ctl.period(t, eta)
        t += dt
    return land


def test_goal_is_converted_once_from_ned_to_enu_and_flown_to_arrival():
    ctl, ref, inbox, _ = make()
    inbox.queue.append(Goal("1", 7, north_m=2.0, east_m=1.0, down_m=-4.0, yaw_ned_rad=0.0))
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    kind, t_s, target, _speed = ref.calls[-1]
    assert kind == "goto" and t_s == 1.0
    np.testing.assert_allclose(target, [1.0, 2.0, 4.0, math.pi / 2])  # north 0 rad NED = +90 deg ENU
    assert inbox.acks[-1].accepted and inbox.acks[-1].seq == 7 and inbox.acks[-1].kind == "goal"
    assert inbox.states[-1][0] is LiveState.MOVING
    fly(ctl, 1.1, 2.9, [0.5, 1.0, 3.5, 0.0])  # the reference still moving: no arrival
    assert ctl.arrivals == []
    fly(ctl, 3.0, 4.5, [1.02, 2.03, 4.0, math.pi / 2])
    (arrival,) = ctl.arrivals
    assert arrival["seq"] == 7 and arrival["error_m"] == pytest.approx(math.hypot(0.02, 0.03), abs=1e-4)
    assert arrival["t_arrived_s"] == pytest.approx(3.0, abs=0.05)
    assert arrival["hold_max_m"] == pytest.approx(math.hypot(0.02, 0.03), abs=1e-4)  # measured 1 s after
    assert LiveState.ARRIVED in [s for s, _ in inbox.states]
    assert ctl.summary()["accepted"] == {"goal": 1}


def test_yaw_none_keeps_the_heading():
    assert math.isnan(goal_eta_enu(Goal("1", 1, 0.0, 0.0, -3.0))[3])


@pytest.mark.parametrize(
    "cmd, kind",
    [
        (Goal("2", 1, 0.0, 0.0, -3.0), "wrong_vehicle"),
        (Goal("1", 2, math.nan, 0.0, -3.0), "non_finite"),
        (Goal("1", 3, 0.0, math.inf, -3.0), "non_finite"),
        (Goal("1", 4, 0.0, 0.0, -0.5), "min_altitude"),
        (Goal("1", 5, 30.0, 0.0, -3.0), "geofence"),
        (Goal("1", 6, 0.0, 0.0, -12.0), "geofence"),
        (Goal("1", 7, 0.0, 0.0, -3.0, speed_m_s=-1.0), "malformed"),
        (
            Trajectory("1", 8, (TrajectoryPoint(0.0, 0.0, 0.0, -3.0), TrajectoryPoint(1.0, 5.0, 0.0, -3.0))),
            "too_fast",
        ),
        (Trajectory("1", 9, (TrajectoryPoint(0.0, 0.0, 0.0, -3.0),)), "malformed"),
        (
            Trajectory("1", 10, (TrajectoryPoint(0.0, 0.0, 0.0, -3.0), TrajectoryPoint(5.0, 0.0, 0.0, -0.2))),
            "min_altitude",
        ),
    ],
)
def test_refused_commands_never_touch_the_reference(cmd, kind):
    ctl, ref, inbox, lines = make()
    inbox.queue.append(cmd)
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    assert ref.calls == []
    (ack,) = inbox.acks
    assert not ack.accepted and ack.refusal.kind == kind and ack.seq == cmd.seq
    assert ctl.summary()["refused"] == {kind: 1}
    assert any(kind in line for line in lines)


def test_the_references_own_limit_check_refuses_as_too_fast():
    ctl, ref, inbox, _ = make()
    ref.too_fast = "3 m/s asked; the limit is 2 m/s"
    inbox.queue.append(Goal("1", 1, 1.0, 0.0, -3.0, speed_m_s=3.0))
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    assert ref.calls == [] and inbox.acks[-1].refusal.kind == "too_fast"


def test_refusals_from_the_way_in_are_counted_and_a_good_goal_after_them_flies():
    ctl, ref, inbox, _ = make()
    inbox.queue += [Refusal("malformed", "not JSON"), Goal("1", 2, 1.0, 0.0, -3.0)]
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    assert ctl.summary()["refused"] == {"malformed": 1}
    assert [c[0] for c in ref.calls] == ["goto"]


def test_trajectory_knots_are_the_trajectorys_own_times():
    ctl, ref, inbox, _ = make()
    pts = (TrajectoryPoint(0.0, 0.0, 0.0, -3.0), TrajectoryPoint(2.0, 1.0, 1.0, -3.0))
    inbox.queue.append(Trajectory("1", 3, pts))
    ctl.period(5.0, [0.0, 0.0, 3.0, 0.0])
    kind, t_s, knots = ref.calls[-1]
    assert kind == "follow" and t_s == 5.0 and list(knots) == [0.0, 2.0]
    assert inbox.acks[-1].kind == "trajectory" and inbox.acks[-1].accepted


def test_hold_command_stops_the_reference():
    ctl, ref, inbox, _ = make()
    inbox.queue += [Goal("1", 1, 3.0, 0.0, -3.0), Hold("1", 2)]
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    assert [c[0] for c in ref.calls] == ["goto", "hold"]
    assert inbox.states[-1][0] is LiveState.HOLDING


def test_silence_holds_within_one_period_once_and_is_reported():
    ctl, ref, inbox, lines = make(timeout_s=2.0)
    inbox.queue.append(Goal("1", 1, 3.0, 0.0, -3.0))
    ctl.period(1.0, [0.0, 0.0, 3.0, 0.0])
    dt = 1 / 30
    t = 1.0
    while not any(c[0] == "hold" for c in ref.calls):
        t += dt
        ctl.period(t, [0.0, 0.0, 3.0, 0.0])
    assert 3.0 <= t < 3.0 + dt + 1e-9  # the first period at or after the timeout
    fly(ctl, t + dt, t + 3.0, [0.0, 0.0, 3.0, 0.0])
    assert [c[0] for c in ref.calls].count("hold") == 1  # said once per silence
    (timeout,) = ctl.summary()["timeouts"]
    assert timeout["silent_s"] == pytest.approx(2.0, abs=dt)
    assert any(s is LiveState.HOLDING and d.get("why") == "timeout" for s, d in inbox.states)
    assert any("no command for 2 s" in line for line in lines)


def test_land_ends_the_live_flight_and_what_follows_is_refused():
    ctl, ref, inbox, _ = make()
    inbox.queue += [Land("1", 1), Goal("1", 2, 1.0, 0.0, -3.0)]
    assert ctl.period(1.0, [0.0, 0.0, 3.0, 0.0]) is True
    assert ref.calls == []
    assert [a.accepted for a in inbox.acks] == [True, False]
    assert inbox.acks[1].refusal.kind == "not_flying"
    assert inbox.states[-1][0] is LiveState.LANDING


def test_commands_before_the_vehicle_is_live_are_refused_not_queued():
    ctl, ref, inbox, _ = make()
    inbox.queue.append(Goal("1", 1, 1.0, 0.0, -3.0))
    ctl.refuse_pending("the vehicle is not live (climb)")
    assert ref.calls == [] and inbox.acks[-1].refusal.kind == "not_flying"


def test_state_is_published_a_few_times_a_second_when_nothing_changes():
    ctl, _, inbox, _ = make()
    n0 = len(inbox.states)
    fly(ctl, 0.0, 2.0, [0.0, 0.0, 3.0, 0.0])
    assert 7 <= len(inbox.states) - n0 <= 9  # 4 Hz over 2 s


def test_a_replaced_goal_keeps_the_real_reference_c2_and_is_recorded():
    from offboard.config import load_config
    from offboard.live.reference import LiveLimits, LiveReference

    cfg = load_config()
    ref = LiveReference([0.0, 0.0, 3.0, 0.0], 0.0, LiveLimits.from_vehicle(cfg.vehicle, cfg.controller.mu_max))
    inbox = FakeInbox()
    ctl = LiveControl(ref, inbox, CheckLimits(1.0, FENCE), LiveSettings(), lambda _l: None, speed_m_s=2.0)
    ctl.begin(0.0)
    inbox.queue.append(Goal("1", 1, 0.0, 4.0, -3.0))
    ctl.period(0.5, [0.0, 0.0, 3.0, 0.0])
    inbox.queue.append(Goal("1", 2, 3.0, 0.0, -4.0))
    ctl.period(2.0, [1.0, 0.0, 3.0, 0.0])  # mid-way: moving, accelerating
    inbox.queue.append(Trajectory("1", 3, (TrajectoryPoint(0.0, 3.0, 0.0, -4.0), TrajectoryPoint(4.0, 4.0, 1.0, -4.0))))
    ctl.period(2.5, [1.0, 0.0, 3.0, 0.0])
    first, replaced, follow = ctl.summary()["switches"]
    assert replaced["moving"] and replaced["seq"] == 2 and follow["kind"] == "trajectory"
    v_before = ref.sample(2.0 - 1e-6).eta_dot
    assert np.linalg.norm(v_before[:3]) > 0.3  # the first goal was under way
    for sw in (first, replaced, follow):
        assert sw["jump_m"] < 1e-9 and sw["jump_m_s"] < 1e-9 and sw["jump_m_s2"] < 1e-9, sw
    assert [a.accepted for a in inbox.acks] == [True, True, True]
