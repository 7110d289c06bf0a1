"""Yaw wrap to (-pi, pi] and its use in the NMPC's tracking error."""

import casadi as ca
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from offboard.controllers.ocp import OcpSpec
from offboard.frames import wrap_pi


@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_pi_range_and_equivalence(angle):
    w = wrap_pi(angle)
    assert -np.pi < w <= np.pi
    assert np.isclose(np.cos(w), np.cos(angle), atol=1e-9) and np.isclose(np.sin(w), np.sin(angle), atol=1e-9)


def test_wrap_pi_edges():
    assert wrap_pi(np.pi) == np.pi
    assert wrap_pi(-np.pi) == np.pi
    assert np.isclose(wrap_pi(3 * np.pi / 2), -np.pi / 2)


def test_tracking_error_turns_the_short_way_round():
    x = ca.SX.sym("x", 8)
    ref = ca.SX.sym("r", 4)
    f = ca.Function("e", [x, ref], [OcpSpec.tracking_error(x, ref)])
    e = np.asarray(f(np.r_[0, 0, 0, np.pi - 0.1, np.zeros(4)], np.r_[0, 0, 0, -np.pi + 0.1])).ravel()
    assert np.isclose(e[3], 0.2)


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_pi_scalar_path_gives_the_array_paths_bits(angle):
    # floats take a path without arrays (it runs several times a period); arrays keep numpy's
    as_array = wrap_pi(np.array([angle]))[0]
    assert wrap_pi(angle) == as_array and wrap_pi(np.float64(angle)) == as_array
    assert type(wrap_pi(angle)) is float
