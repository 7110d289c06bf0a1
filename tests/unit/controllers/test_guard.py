"""The limit-cycle guard on synthetic command histories (pure) and on a real ControlStack."""

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack
from offboard.controllers.guard import FLIGHT_SETTINGS, GuardedStack, GuardLevel, GuardSettings, LimitCycleGuard
from tests.conftest import CONFIG

DT = 1 / 30
MU_MAX = np.array([4.0, 4.0, 5.0, 3.0])


def _feed(guard, mu_of_t, seconds):
    verdicts = []
    for k in range(int(seconds / DT)):
        t = k * DT
        verdicts.append((t, guard.update(t, mu_of_t(t))))
    return verdicts


def _first(verdicts, level):
    return next((t for t, v in verdicts if v.level >= level), None)


def test_the_mission_itself_never_triggers_it():
    # the paper reference's commands: slow sines (0.02-0.04 Hz) of up to 3 m/s, plus sensor-like jitter
    rng = np.random.default_rng(0)
    guard = LimitCycleGuard(DT, MU_MAX)
    verdicts = _feed(
        guard,
        lambda t: (
            np.array([3 * np.sin(0.12 * t), 3.5 * np.cos(0.24 * t), 1.0 * np.sin(0.24 * t), 0.5 * np.sin(0.1 * t)])
            + 0.1 * rng.standard_normal(4)
        ),
        60,
    )
    assert _first(verdicts, GuardLevel.DROP_ESTIMATES) is None
    assert guard.report()["events"] == [] and guard.longest_cycle_s == 0.0


def test_a_bang_bang_cycle_drops_the_estimates_within_5_s_then_reduces_the_gain():
    # the limit cycle of an observer chasing an autopilot's unmodelled response: x between its bounds
    guard = LimitCycleGuard(DT, MU_MAX)
    cycle = lambda t: np.array([4.0 * np.sign(np.sin(2 * np.pi * 0.45 * t)), 0.0, 0.0, 0.0])  # noqa: E731
    verdicts = _feed(guard, cycle, 30)
    t_drop = _first(verdicts, GuardLevel.DROP_ESTIMATES)
    t_gain = _first(verdicts, GuardLevel.REDUCE_GAIN)
    assert t_drop is not None and t_drop <= 5.0
    assert t_gain is not None and t_drop + 7.9 <= t_gain <= t_drop + 9.0  # escalate_after_s = 8 s
    assert guard.gain == GuardSettings().min_gain  # halved each 8 s while it kept cycling, then floored
    assert "limit cycle on x (" in guard.events[0] and "estimates dropped" in guard.events[0]
    assert "x (oscillating and at its bound)" in guard.events[1]
    # only the cycling axis is scaled, by a pure gain
    np.testing.assert_array_equal(guard.shape(np.array([4.0, 1.0, 1.0, 1.0])), [2.0, 1.0, 1.0, 1.0])
    # ... on what it adds beyond the feed-forward: the reference's own command passes whole (scaled
    # with the rest, the vehicle would lag the reference)
    ff = np.array([1.5, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(guard.shape(np.array([3.5, 1.0, 1.0, 1.0]), ff), [2.5, 1.0, 1.0, 1.0])


def test_bang_bang_saturation_triggers_it_a_one_sided_one_does_not():
    # one-sided: the paper's start is 5 m below the reference, the NMPC climbs at its bound for seconds
    guard = LimitCycleGuard(DT, MU_MAX)
    assert _first(_feed(guard, lambda t: np.array([0.0, -4.0, 0.0, 0.0]), 8), GuardLevel.DROP_ESTIMATES) is None
    # from bound to bound every 3.5 s (too slow to count as swings of the oscillation test): saturation
    guard = LimitCycleGuard(DT, MU_MAX)
    verdicts = _feed(guard, lambda t: np.array([0.0, -4.0 if (t // 3.5) % 2 else 4.0, 0.0, 0.0]), 10)
    t_drop = _first(verdicts, GuardLevel.DROP_ESTIMATES)
    assert t_drop is not None and t_drop <= 7.5
    assert "y (" in guard.events[0] and "at its bound" in guard.events[0]


def test_a_slow_or_damped_swing_is_no_limit_cycle():
    guard = LimitCycleGuard(DT, MU_MAX)
    # 0.04 Hz (the mission's own pace, half-period 12.5 s > 6 s) at full amplitude, and a 0.5 Hz swing
    # that decays in 2 s
    verdicts = _feed(
        guard,
        lambda t: np.array(
            [3.5 * np.sin(2 * np.pi * 0.04 * t), 3.0 * np.exp(-t / 1.0) * np.sin(2 * np.pi * 0.5 * t), 0, 0]
        ),
        40,
    )
    assert _first(verdicts, GuardLevel.DROP_ESTIMATES) is None


def test_nominal_has_no_estimates_to_drop_so_it_reduces_the_gain_first():
    guard = LimitCycleGuard(DT, MU_MAX, can_drop_estimates=False)
    verdicts = _feed(guard, lambda t: np.array([0, 0, 5.0 * np.sign(np.sin(2 * np.pi * 0.4 * t)), 0]), 10)
    levels = {v.level for _, v in verdicts}
    assert GuardLevel.DROP_ESTIMATES not in levels and GuardLevel.REDUCE_GAIN in levels
    assert guard.gain == 0.5 and guard.axis_gain.tolist() == [1.0, 1.0, 0.5, 1.0]


def test_guarded_stack_drops_observer_and_adaptive_law_and_still_steps():
    config = load_config(CONFIG / "m100.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = GuardedStack(
        ControlStack(ControllerKind.ADAPTIVE_MOD, config.vehicle, config.controller, scenario.reference)
    )
    assert stack.guard.can_drop_estimates
    eta, nu = np.array(scenario.eta0, float), np.zeros(4)
    stack.step(0.0, eta, nu)
    stack.drop_estimates()
    assert stack.observer is None and stack.adaptive is None
    out = stack.step(DT, eta, nu)
    assert np.all(np.isfinite(out.mu)) and not np.any(out.d_hat_observer) and not np.any(out.mu_adaptive)
    assert stack.report()["level"] == "normal"
    nominal = GuardedStack(ControlStack(ControllerKind.NOMINAL, config.vehicle, config.controller, scenario.reference))
    assert not nominal.guard.can_drop_estimates


def test_a_slow_growing_wind_up_cycle_is_caught():
    # an observer winding up against an autopilot's descent limit (below the z bound): z commands
    # swinging slowly and growing to the bound
    guard = LimitCycleGuard(DT, MU_MAX)
    verdicts = _feed(guard, lambda t: np.array([0, 0, min(5.0, 1.0 + 0.1 * t) * np.sin(2 * np.pi * 0.1 * t), 0]), 40)
    t_drop = _first(verdicts, GuardLevel.DROP_ESTIMATES)
    assert t_drop is not None and t_drop <= 25.0
    assert "limit cycle on z" in guard.events[0]


def test_a_swing_that_keeps_the_error_small_is_the_controller_working():
    """The paper's disturbance steps every 5 s make the command swing at 0.1 Hz; with the
    tracking error at centimetres that is rejection, not a limit cycle (cf. the 0.3 m floor)."""
    mu_max = np.array([4.0, 4.0, 5.0, 3.0])
    dt = 1.0 / 30.0

    def fly(error_m):
        guard = LimitCycleGuard(dt, mu_max)
        flagged = False
        for k in range(int(40 / dt)):
            t = k * dt
            mu = np.array([2.0 if int(t // 5) % 2 else -2.0, 0.0, 0.0, 0.0])
            flagged |= guard.update(t, mu, (error_m, error_m, 0.0, 0.0)).cycling[0]
        return flagged

    assert not fly(0.05)
    assert fly(0.8)


def test_the_ringing_after_disturbance_steps_is_no_limit_cycle():
    # behind a 0.3 s loop delay the command rang at ~0.8 Hz for two periods after each of the paper's
    # steps (5 s apart), with the tracking error above the floor: a damped response, not a cycle
    guard = LimitCycleGuard(DT, MU_MAX)

    def ringing(t):
        x = sum(
            2.5 * np.exp(-(t - ts) / 0.8) * np.sin(2 * np.pi * 0.8 * (t - ts)) for ts in (5, 10, 15, 20, 25) if t >= ts
        )
        return np.array([x, 0.0, 0.0, 0.0])

    verdicts = [(k * DT, guard.update(k * DT, ringing(k * DT), (0.5, 0.5, 0.0, 0.0))) for k in range(int(30 / DT))]
    assert _first(verdicts, GuardLevel.DROP_ESTIMATES) is None
    # the same pace sustained is one
    guard = LimitCycleGuard(DT, MU_MAX)
    verdicts = [
        (
            k * DT,
            guard.update(k * DT, np.array([2.5 * np.sin(2 * np.pi * 0.8 * k * DT), 0, 0, 0]), (0.5, 0.5, 0.0, 0.0)),
        )
        for k in range(int(10 / DT))
    ]
    assert _first(verdicts, GuardLevel.DROP_ESTIMATES) <= 3.0


def test_swings_before_start_after_are_not_counted_later():
    # the catch-up to the reference swings the command by design; at start_after the guard starts afresh
    guard = LimitCycleGuard(DT, MU_MAX, GuardSettings(start_after_s=12.0))
    swing = lambda t: np.array([2.0 * np.sin(2 * np.pi * 0.45 * t) if t < 12.5 else 0.0, 0, 0, 0])  # noqa: E731
    assert _first(_feed(guard, swing, 20), GuardLevel.DROP_ESTIMATES) is None


def test_bang_bang_from_the_start_is_caught_within_5_s_in_flight():
    # a dead time the vehicle file does not declare: x from bound to bound from the scenario's first
    # second; waiting for start_after_s (12 s) would let it cycle for 12 s
    guard = LimitCycleGuard(DT, MU_MAX, FLIGHT_SETTINGS)
    bang = lambda t: np.array([4.0 * np.sign(np.sin(2 * np.pi * 0.35 * t)), 0.0, 0.0, 0.0])  # noqa: E731
    t_drop = _first(_feed(guard, bang, 8), GuardLevel.DROP_ESTIMATES)
    assert t_drop is not None and t_drop <= 5.0
    # ... and so is one from +4 to -3.4 m/s (bound to nearly the other bound: the wide band)
    near = LimitCycleGuard(DT, MU_MAX, FLIGHT_SETTINGS)
    swing = lambda t: np.array([0.3 + 3.7 * np.sign(np.sin(2 * np.pi * 0.35 * t)), 0.0, 0.0, 0.0])  # noqa: E731
    t_near = _first(_feed(near, swing, 8), GuardLevel.DROP_ESTIMATES)
    assert t_near is not None and t_near <= 6.0
    # the catch-up climbing at one bound is no cycle, nor is a swing over half the bound before 12 s
    climb = LimitCycleGuard(DT, MU_MAX, FLIGHT_SETTINGS)
    assert _first(_feed(climb, lambda t: np.array([0.0, 0.0, 5.0, 0.0]), 11), GuardLevel.DROP_ESTIMATES) is None
    half = LimitCycleGuard(DT, MU_MAX, FLIGHT_SETTINGS)
    inside = lambda t: np.array([2.0 * np.sin(2 * np.pi * 0.45 * t), 0.0, 0.0, 0.0])  # noqa: E731
    assert _first(_feed(half, inside, 11), GuardLevel.DROP_ESTIMATES) is None


def test_an_oscillation_the_reference_asks_for_is_no_limit_cycle():
    """An excitation flight (identify.toml's multisine, 0.05-0.6 Hz) swings the command fast by
    design; judged on the command itself, the guard would halve a nominal identification flight's
    x/y commands. Judged on what the command adds to the reference's feed-forward, it is left alone;
    a cycle on top of that feed-forward is still caught."""

    def excitation(t):
        return np.array([1.5 * np.sin(1.152 * t) + 1.0 * np.sin(2.409 * t), 1.5 * np.sin(1.361 * t), 0.0, 0.0])

    def fly(expected, extra):
        guard = LimitCycleGuard(DT, MU_MAX)
        for k in range(int(30 / DT)):
            t = k * DT
            guard.update(t, excitation(t) + extra(t), (0.8, 0.8, 0.0, 0.0), excitation(t) if expected else None)
        return guard

    assert fly(False, lambda t: 0.0).events  # the command alone looks like a cycle
    assert not fly(True, lambda t: 0.0).events  # the reference asked for it
    cycle = lambda t: np.array([1.5 * np.sign(np.sin(2 * np.pi * 0.45 * t)), 0.0, 0.0, 0.0])
    caught = fly(True, cycle)
    assert caught.events and "limit cycle on x" in caught.events[0]


def test_guarded_stack_expects_the_models_feed_forward_when_the_command_acts():
    config = load_config(CONFIG / "vehicles" / "px4-sih.toml")
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    inner = ControlStack(ControllerKind.NOMINAL, config.vehicle, config.controller, scenario.reference)
    stack = GuardedStack(inner)
    t_act = 20.0 - 0.05 + inner.delay.horizon_shift_s
    ref = scenario.reference.sample(np.array([t_act]))
    want = inner.feedforward(ref.eta[:, 3], ref.eta_dot, ref.eta_ddot)[0]
    stack.step(20.0, np.array(scenario.eta0, float), np.zeros(4), 0.05)  # the stack keeps that figure
    np.testing.assert_allclose(inner.reference_ff, want, atol=1e-9)
    assert inner.delay.horizon_shift_s > 0.2 and np.all(np.isfinite(want)) and abs(want[0]) > 0.1


def test_a_cycle_is_over_when_its_next_swing_is_overdue():
    # a 0.45 Hz bang-bang cycle for 10 s, then the command settles (as it does once the estimates are
    # dropped). Flagged until the next crossing is regularity (2) x the half-period (1.1 s) late:
    # ~2.2 s, not max_half_period_s (6 s)
    guard = LimitCycleGuard(DT, MU_MAX)
    cycle = lambda t: np.array([4.0 * np.sign(np.sin(2 * np.pi * 0.45 * t)) if t < 10 else 0.0, 0, 0, 0])  # noqa: E731
    verdicts = _feed(guard, cycle, 20)
    flagged = [t for t, v in verdicts if v.cycling[0]]
    assert flagged and 10.0 < flagged[-1] <= 10.0 + 2 * 1 / 0.9 + 0.1
    assert flagged[-1] - flagged[0] == pytest.approx(guard.longest_cycle_s, abs=2 * DT)


def test_the_running_windows_equal_their_direct_sums():
    # the guard keeps its error and saturation windows as running sums (plain floats: numpy's per-call
    # cost on 4-vectors was half the guard's time); against the windows computed whole, every period
    rng = np.random.default_rng(7)
    guard = LimitCycleGuard(DT, MU_MAX)
    s = guard.s
    n_err, n_sat = int(round(s.error_window_s / DT)), int(round(s.saturation_window_s / DT))
    errors = rng.choice([0.0, 0.25, 0.35, 1.0], size=(1000, 4)) * rng.uniform(0.5, 1.5, (1000, 4))
    errors[[150, 400, 401, 700], [0, 1, 1, 3]] = np.nan  # a NaN costs nothing while it is in the window
    mus = rng.choice([-1.0, 0.0, 1.0], size=(1000, 4)) * MU_MAX
    for k in range(1000):
        window = errors[max(0, k + 1 - n_err) : k + 1]
        rms = np.sqrt(np.mean(window**2, axis=0))
        assert guard._costly(errors[k]) == [bool(r >= f) for r, f in zip(rms, s.error_floor)]
        sat = mus[max(0, k + 1 - n_sat) : k + 1]
        both = (np.mean(sat >= MU_MAX, axis=0) >= s.saturation_fraction) & (
            np.mean(sat <= -MU_MAX, axis=0) >= s.saturation_fraction
        )
        assert guard._bang_bang(mus[k]) == (both.tolist() if k + 1 >= n_sat else [False] * 4)
