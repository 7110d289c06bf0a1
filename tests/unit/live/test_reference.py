"""LiveReference: C2 at every switch, within the limits, at rest on the target, yaw the short way."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightspec.vehicle import VehicleSpec
from offboard.controllers.settings import ControllerConfig
from offboard.live.reference import JERK_PER_ACCEL_1_S, LiveLimits, LiveReference, TooFast

LIMITS = LiveLimits(2.4, 3.0, 2.0, 1.5, 1.8, 1.0)
TOL = 1.0 + 1e-3  # the duration search keeps 0.995 of each limit; dense sampling here


def _jumps(ref, t_s):
    """|left - right| of (eta, eta', eta'') at t_s, yaw unwrapped."""
    eps = 1e-9
    left = ref._eval(np.array([t_s - eps]), 3)
    right = ref._eval(np.array([t_s + eps]), 3)
    return [float(np.abs(r - lf).max()) for lf, r in zip(left, right)]


def _assert_c2(ref, t_s):
    jp, jv, ja = _jumps(ref, t_s)
    assert jp < 1e-7 and jv < 1e-7 and ja < 1e-6, (t_s, jp, jv, ja)


def _assert_within(ref, t0, t1, limits=LIMITS):
    t = np.linspace(t0, t1, 20001)
    _, v, a = ref._eval(t, 3)
    assert np.hypot(v[:, 0], v[:, 1]).max() <= limits.speed_m_s * TOL
    assert v[:, 2].max() <= limits.climb_m_s * TOL
    assert -v[:, 2].min() <= limits.descent_m_s * TOL
    assert np.hypot(a[:, 0], a[:, 1]).max() <= limits.accel_m_s2 * TOL
    assert np.abs(a[:, 2]).max() <= limits.accel_m_s2 * TOL
    assert np.abs(v[:, 3]).max() <= limits.yaw_rate_rad_s * TOL
    assert np.abs(a[:, 3]).max() <= limits.yaw_accel_rad_s2 * TOL
    # and nothing jumps between samples (C2 everywhere, not only at the switches we know)
    dt = t[1] - t[0]
    jerk_max = JERK_PER_ACCEL_1_S * max(limits.accel_m_s2, limits.yaw_accel_rad_s2)
    assert np.abs(np.diff(a, axis=0)).max() < 2 * jerk_max * dt


def test_goto_arrives_at_rest_on_the_target():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    t_arr = ref.goto(1.0, [10, -4, 8, 1.0])
    assert t_arr > 1.0 and ref.moving(2.0) and not ref.moving(t_arr + 1e-6)
    for t in (t_arr, t_arr + 5.0):
        p, v, a = ref.state(t)
        np.testing.assert_allclose(p, [10, -4, 8, 1.0], atol=1e-9)
        np.testing.assert_allclose(v, 0, atol=1e-9)
        np.testing.assert_allclose(a, 0, atol=1e-9)
    np.testing.assert_allclose(ref.target_eta_enu(), [10, -4, 8, 1.0], atol=1e-12)
    _assert_c2(ref, 1.0)
    _assert_c2(ref, t_arr)
    _assert_within(ref, 0, t_arr + 1)
    # the shortest duration: some limit is reached (here the horizontal speed)
    _, v, _ = ref._eval(np.linspace(1, t_arr, 4001), 3)
    assert np.hypot(v[:, 0], v[:, 1]).max() > 0.99 * LIMITS.speed_m_s


def test_replaced_goal_and_hold_mid_way_are_c2():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    t1 = ref.goto(0.0, [20, 0, 5, np.nan])
    t_mid = t1 / 2
    t2 = ref.goto(t_mid, [0, 10, 7, np.nan])  # turns while at full speed
    _assert_c2(ref, t_mid)
    t_hold = 0.5 * (t_mid + t2)
    t_stop = ref.hold(t_hold)
    _assert_c2(ref, t_hold)
    _assert_c2(ref, t_stop)
    _assert_within(ref, 0, t_stop + 1)
    p_stop = ref.state(t_stop)[0]
    np.testing.assert_allclose(ref.state(t_stop + 3)[0], p_stop, atol=1e-12)
    np.testing.assert_allclose(ref.target_eta_enu(), p_stop, atol=1e-12)
    assert ref.state(t_stop)[0][3] == pytest.approx(0.0)  # NaN yaw kept the heading


def test_hold_at_rest_is_immediate():
    ref = LiveReference([1, 2, 3, 0.5], 0.0, LIMITS)
    assert ref.hold(4.0) == 4.0
    assert not ref.moving(4.0)


def test_yaw_goes_the_short_way_across_pi_and_the_sampled_yaw_is_wrapped():
    ref = LiveReference([0, 0, 5, 3.0], 0.0, LIMITS)
    t_arr = ref.goto(0.0, [0, 0, 5, -3.0])
    t = np.linspace(0, t_arr, 2001)
    psi = ref._eval(t, 1)[0][:, 3]
    assert psi.min() >= 3.0 - 1e-9 and psi[-1] == pytest.approx(2 * np.pi - 3.0)  # through +pi, 0.28 rad
    sampled = ref.sample(t).eta[:, 3]
    assert np.all(np.abs(sampled) <= np.pi)
    np.testing.assert_allclose(np.unwrap(sampled), psi, atol=1e-9)
    assert t_arr < 3.0  # a short turn, not the long way round (5.98 rad)


def test_reference_sample_equals_sample():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    ref.goto(0.5, [3, 4, 6, 2.0])
    t = np.linspace(0, 10, 31)
    a, b = ref.reference.sample(t), ref.sample(t)
    for x, y in ((a.eta, b.eta), (a.eta_dot, b.eta_dot), (a.eta_ddot, b.eta_ddot)):
        np.testing.assert_array_equal(x, y)
    one = ref.reference.sample(t[6])
    assert one.eta.shape == (4,)
    np.testing.assert_allclose(one.eta, a.eta[6], atol=1e-12)


def test_follow_joins_c2_from_a_moving_state_and_ends_at_rest():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    ref.goto(0.0, [6, 0, 5, np.nan])
    t_s = 2.0
    pts = [[6, 1, 5, 0], [8, 1, 5, 0], [8, 3, 6, 3.0], [6, 3, 6, -3.0]]
    assert ref.check_follow(t_s, [0, 4, 8, 12], pts) is None
    t_end = ref.follow(t_s, [0, 4, 8, 12], pts)
    _assert_c2(ref, t_s)
    _assert_c2(ref, t_end)
    _assert_within(ref, 0, t_end + 1)
    p, v, a = ref.state(t_end)
    np.testing.assert_allclose(p[:3], [6, 3, 6], atol=1e-9)
    assert p[3] % (2 * np.pi) == pytest.approx(-3.0 % (2 * np.pi))
    np.testing.assert_allclose(v, 0, atol=1e-9)
    np.testing.assert_allclose(a, 0, atol=1e-9)
    # it flies to the first point, then through the others at their own times
    lead = t_end - t_s - 12
    assert lead > 0
    for k, pt in zip([4, 8], pts[1:3]):
        np.testing.assert_allclose(ref.state(t_s + lead + k)[0][:3], pt[:3], atol=1e-9)


def test_follow_from_rest_at_the_first_point_keeps_its_times():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    t_end = ref.follow(1.0, [0, 5, 10], [[0, 0, 5, 0], [4, 0, 5, 0], [4, 4, 5, 0]])
    assert t_end == pytest.approx(11.0)
    np.testing.assert_allclose(ref.state(6.0)[0][:3], [4, 0, 5], atol=1e-9)
    _assert_within(ref, 0, 12)
    _assert_c2(ref, 1.0)
    _assert_c2(ref, t_end)


def test_too_fast_trajectory_is_refused_and_changes_nothing():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    pts = [[0, 0, 5, 0], [20, 0, 5, 0], [20, 20, 5, 0]]
    reason = ref.check_follow(1.0, [0, 2, 4], pts)
    assert reason is not None and "limit" in reason
    with pytest.raises(TooFast):
        ref.follow(1.0, [0, 2, 4], pts)
    assert ref.pieces == 1 and not ref.moving(1.5)
    assert "times" in ref.check_follow(1.0, [0, 2, 1], pts)


def test_check_names_a_speed_above_the_limit():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    assert "above" in ref.check(0.0, [1, 1, 5, 0], speed_m_s=5.0)
    assert ref.check(0.0, [1, 1, 5, 0], speed_m_s=1.0) is None
    assert ref.check(0.0, [1, np.inf, 5, 0]) is not None
    with pytest.raises(ValueError):
        ref.goto(0.0, [1, 1, 5, 0], speed_m_s=5.0)


def test_goal_speed_caps_the_approach():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    t_arr = ref.goto(0.0, [10, 0, 5, 0], speed_m_s=1.0)
    _assert_within(ref, 0, t_arr, LIMITS.capped(1.0))


def test_pruning_keeps_memory_bounded():
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(100):
        ref.goto(t, [*rng.uniform(-5, 5, 2), rng.uniform(3, 8), rng.uniform(-3, 3)])
        t += 1.5
    assert ref.pieces <= 6


def test_limits_from_vehicle():
    mu = ControllerConfig().mu_max
    lim = LiveLimits.from_vehicle(VehicleSpec(), mu)
    assert lim.speed_m_s == pytest.approx(0.6 * min(mu[0], mu[1]))
    assert lim.yaw_rate_rad_s == pytest.approx(0.6 * mu[3])
    assert lim.accel_m_s2 > 0 and lim.yaw_accel_rad_s2 > 0
    with pytest.raises(ValueError, match="speed_m_s"):
        LiveLimits(0.0, 1, 1, 1, 1, 1)


_goal = st.tuples(
    st.floats(-8, 8), st.floats(-8, 8), st.floats(2, 9), st.one_of(st.just(float("nan")), st.floats(-3.14, 3.14))
)
_step = st.one_of(
    st.tuples(st.just("goto"), st.floats(0.05, 6), _goal),
    st.tuples(st.just("hold"), st.floats(0.05, 6), st.none()),
    st.tuples(st.just("follow"), st.floats(0.05, 6), st.tuples(st.floats(-3, 3), st.floats(-3, 3))),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(_step, min_size=1, max_size=6))
def test_random_sequences_stay_c2_and_within_limits(steps):
    ref = LiveReference([0, 0, 5, 0.0], 0.0, LIMITS)
    t, switches = 0.0, []
    for kind, dt, arg in steps:
        t += dt
        if kind == "goto":
            end = ref.goto(t, list(arg))
        elif kind == "hold":
            end = ref.hold(t)
        else:
            p = ref.state(t)[0]
            pts = [p + [0, 0, 0, 0], p + [arg[0], 0, 0, 0.5], p + [arg[0], arg[1], 0.5, 1.0]]
            try:
                end = ref.follow(t, [0, 6, 12], pts)
            except TooFast:
                continue
        switches += [t, end]
    for s in switches:
        _assert_c2(ref, s)
    _assert_within(ref, 0, max(switches) + 1)
    assert not ref.moving(ref.arrival_s() + 1e-9)
