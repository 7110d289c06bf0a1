"""frames.py: every conversion against hand-worked cases and round-tripped both ways."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard import frames as fr

finite = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-20, 20, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
TOL = 1e-9  # pure trigonometry on O(50) magnitudes: round-off only


def test_axes_map_as_the_convention_says():
    np.testing.assert_allclose(fr.vec_enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(fr.vel_body_flu_to_frd_m_s([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert fr.yaw_rate_flu_to_frd_rad_s(0.4) == -0.4


def test_yaw_cardinal_headings():
    # facing east: ENU 0, NED pi/2; facing north: ENU pi/2, NED 0; facing west: ENU pi, NED -pi/2
    assert math.isclose(fr.yaw_enu_to_ned_rad(0.0), math.pi / 2)
    assert math.isclose(fr.yaw_enu_to_ned_rad(math.pi / 2), 0.0, abs_tol=TOL)
    assert math.isclose(fr.yaw_enu_to_ned_rad(math.pi), -math.pi / 2)
    # facing south: ENU -pi/2 -> NED pi (the wrap must give +pi, never -pi)
    assert fr.yaw_enu_to_ned_rad(-math.pi / 2) == math.pi


def test_body_velocity_of_a_vehicle_flying_north_facing_north():
    eta, nu = fr.model_state_from_ned([10.0, 5.0, -2.0], [3.0, 0.0, -1.0], 0.0, 0.2)
    np.testing.assert_allclose(eta, [5.0, 10.0, 2.0, math.pi / 2], atol=TOL)
    np.testing.assert_allclose(nu, [3.0, 0.0, 1.0, -0.2], atol=TOL)


def test_body_velocity_sideways_facing_east():
    # facing east (psi_ned = pi/2) and moving north: the vehicle slides to its left
    _, nu = fr.model_state_from_ned([0, 0, 0], [2.0, 0.0, 0.0], math.pi / 2, 0.0)
    np.testing.assert_allclose(nu[:3], [0.0, 2.0, 0.0], atol=TOL)


def test_body_ned_setpoint_matches_px4_rotation():
    # PX4 BODY_NED: vN = c vx - s vy, vE = s vx + c vy. Facing east, forward 1 m/s and left 1 m/s
    sp = fr.setpoint_body_ned_from_mu([1.0, 1.0, 0.5, 0.3])
    assert (sp.coordinate_frame, sp.type_mask) == (8, 1479)
    np.testing.assert_allclose(sp.values, [1.0, -1.0, -0.5, -0.3])
    v_ned = fr.vel_body_frd_to_world_ned_m_s(sp.values[:3], math.pi / 2)
    np.testing.assert_allclose(v_ned, [1.0, 1.0, -0.5], atol=TOL)  # left of east is north


def test_local_ned_setpoint_is_the_same_motion_as_body_ned():
    mu = np.array([1.2, -0.7, 0.4, 0.1])
    psi_enu = 2.5
    body = fr.setpoint_body_ned_from_mu(mu)
    local = fr.setpoint_local_ned_from_mu(mu, psi_enu)
    assert local.coordinate_frame == 1
    np.testing.assert_allclose(
        fr.vel_body_frd_to_world_ned_m_s(body.values[:3], fr.yaw_enu_to_ned_rad(psi_enu)), local.values[:3], atol=TOL
    )


@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_range(a):
    w = fr.wrap_pi(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-6) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-6)


@given(angle)
def test_yaw_round_trip(psi):
    back = fr.yaw_ned_to_enu_rad(fr.yaw_enu_to_ned_rad(psi))
    assert math.isclose(back, fr.wrap_pi(psi), abs_tol=1e-9) or math.isclose(abs(back), math.pi, abs_tol=1e-9)
    assert -math.pi < back <= math.pi


@given(vec3, angle)
def test_world_body_round_trips(v, psi):
    np.testing.assert_allclose(
        fr.vel_body_flu_to_world_enu_m_s(fr.vel_world_enu_to_body_flu_m_s(v, psi), psi), v, atol=1e-9
    )
    np.testing.assert_allclose(
        fr.vel_body_frd_to_world_ned_m_s(fr.vel_world_ned_to_body_frd_m_s(v, psi), psi), v, atol=1e-9
    )
    np.testing.assert_allclose(fr.vec_ned_to_enu(fr.vec_enu_to_ned(v)), v)
    np.testing.assert_allclose(fr.vel_body_frd_to_flu_m_s(fr.vel_body_flu_to_frd_m_s(v)), v)


@settings(max_examples=200)
@given(vec3, vec3, angle, finite)
def test_model_state_round_trip(p, v, psi, w):
    eta = np.array([*p, fr.wrap_pi(psi)])
    nu = np.array([*v, w])
    pos_ned, vel_ned, yaw_ned, rate_ned = fr.model_state_to_ned(eta, nu)
    eta2, nu2 = fr.model_state_from_ned(pos_ned, vel_ned, yaw_ned, rate_ned)
    np.testing.assert_allclose(eta2[:3], eta[:3], atol=1e-9)
    assert math.isclose(math.cos(eta2[3] - eta[3]), 1.0, abs_tol=1e-12)
    np.testing.assert_allclose(nu2, nu, atol=1e-9)


@given(vec3, vec3, angle, finite)
def test_model_state_from_ned_is_the_array_functions_composed(p, v, yaw_ned, rate_ned):
    """The scalar version gives the same bits as the frame functions it stands for."""
    psi_enu = fr.yaw_ned_to_enu_rad(yaw_ned)
    vel_flu = fr.vel_world_enu_to_body_flu_m_s(fr.vec_ned_to_enu(v), psi_enu)
    eta, nu = fr.model_state_from_ned(p, v, yaw_ned, rate_ned)
    assert eta.tolist() == [*fr.vec_ned_to_enu(p).tolist(), psi_enu]
    assert nu.tolist() == [*vel_flu.tolist(), fr.yaw_rate_frd_to_flu_rad_s(rate_ned)]


@given(vec3, st.floats(-3, 3), angle)
def test_setpoint_round_trip(v, w, psi):
    mu = np.array([*v, w])
    np.testing.assert_allclose(fr.mu_from_setpoint(fr.setpoint_body_ned_from_mu(mu)), mu, atol=1e-9)
    np.testing.assert_allclose(fr.mu_from_setpoint(fr.setpoint_local_ned_from_mu(mu, psi), psi), mu, atol=1e-9)


def test_velocity_model_consistent_with_kinematics_J():
    # eta_dot = J(psi) nu with a = b = 0 (eq. 2-3): the world velocity of body nu
    from offboard.model.forms import kinematics_J

    psi = 0.8
    nu = np.array([1.0, 0.5, -0.2, 0.3])
    eta_dot = kinematics_J(psi, (0.0, 0.0)) @ nu
    np.testing.assert_allclose(fr.vel_body_flu_to_world_enu_m_s(nu[:3], psi), eta_dot[:3], atol=TOL)
