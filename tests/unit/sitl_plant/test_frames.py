import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from offboard import frames as offboard_frames
from sitl_plant import frames

angles = st.floats(-50.0, 50.0, allow_nan=False)


@given(angles)
def test_wrap_pi_range_and_equivalence(a):
    w = frames.wrap_pi(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@given(angles)
def test_wrap_agrees_with_offboard_copy(a):
    # the packages keep their own copies on purpose; this test holds them together
    assert math.isclose(frames.wrap_pi(a), offboard_frames.wrap_pi(a), abs_tol=1e-12) or math.isclose(
        abs(frames.wrap_pi(a)), math.pi, abs_tol=1e-12
    )


@given(angles)
def test_yaw_round_trip(psi):
    back = frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(psi))
    assert math.isclose(math.cos(back - psi), 1.0, abs_tol=1e-12)


def test_yaw_conventions():
    assert math.isclose(frames.yaw_enu_to_ned(0.0), math.pi / 2)  # facing east
    assert math.isclose(frames.yaw_enu_to_ned(math.pi / 2), 0.0)  # facing north
    assert math.isclose(frames.yaw_enu_to_ned(-math.pi / 2), math.pi)  # facing south: +pi, not -pi


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))
def test_position_and_body_round_trips(a, b, c):
    assert np.allclose(frames.ned_to_enu(*frames.enu_to_ned(a, b, c)), (a, b, c))
    assert np.allclose(frames.frd_to_flu(*frames.flu_to_frd(a, b, c, 0.5)), (a, b, c, 0.5))
    for psi in (0.0, 1.0, -2.5, math.pi):
        assert np.allclose(frames.enu_to_body_flu(*frames.body_flu_to_enu(a, b, psi), psi), (a, b), atol=1e-9)


@given(st.floats(-5, 5), st.floats(-5, 5), angles)
def test_body_ned_is_the_same_rotation_as_the_model(vx, vy, psi_enu):
    """BODY_NED (FRD x/y rotated by yaw) equals the model's FLU body rotated by psi_enu."""
    n, e = frames.body_ned_to_local_ned(vx, vy, frames.yaw_enu_to_ned(psi_enu))
    x_e, y_n = frames.body_flu_to_enu(vx, -vy, psi_enu)
    assert np.allclose((n, e), (y_n, x_e), atol=1e-9)


def test_quaternion_is_unit_and_yaw_only():
    q = frames.quaternion_ned_from_yaw(1.2)
    assert math.isclose(sum(v * v for v in q), 1.0) and q[1] == q[2] == 0.0
    assert math.isclose(2 * math.atan2(q[3], q[0]), 1.2)


def test_local_to_global_small_offsets():
    lat, lon = frames.local_to_global(111.32, 0.0, 47.0, 8.0)
    assert math.isclose(lat - 47.0, 0.001, rel_tol=0.01) and lon == 8.0
