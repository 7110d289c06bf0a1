"""The 6-DoF physics option: RotorPy airframe + PX4-like cascade + Dryden wind (no network).

Tolerances are about twice what the model does, per quantity."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="the 'sixdof' extra (rotorpy) is not installed")

from sitl_plant import frames  # noqa: E402
from sitl_plant.rigid_body import RigidBodyPlant, equivalent_params  # noqa: E402
from sitl_plant.rigid_body_args import add_args, wind_from_args  # noqa: E402
from sitl_plant.rigid_body_cascade import (
    Cascade,
    Limits,
    Mixer,
    attitude_from_thrust_yaw,  # noqa: E402
    euler_zyx,
)
from sitl_plant.rigid_body_wind import DrydenWind, WindSpec, length_scales_m  # noqa: E402

G = 9.81
HZ = 200


def _fly(plant: RigidBodyPlant, mu, seconds: float, record=None):
    for _ in range(int(round(seconds * HZ))):
        plant.step(mu, None)
        if record is not None:
            record.append((*plant.nu, *plant.attitude_frd(), plant.last_command))


def _airborne(z_m: float = 3.0, wind: WindSpec = WindSpec()) -> RigidBodyPlant:  # noqa: B008 (frozen)
    plant = RigidBodyPlant((0.0, 0.0, 0.0, 0.3), h=1.0 / HZ, wind=wind)
    _fly(plant, (0.0, 0.0, 1.5, 0.0), z_m / 1.5 + 0.5)
    _fly(plant, (0.0, 0.0, 0.0, 0.0), 6.0)
    return plant


@pytest.fixture(scope="module")
def hovering() -> RigidBodyPlant:
    return _airborne()


def test_hover_equilibrium_thrust_is_weight(hovering):
    p = hovering
    mass = p.airframe.mass_kg
    thrust = p._k_eta * float(np.sum(p.rotor_speeds_rad_s**2))
    # the rotors carry the weight: 0.2 % (the integrator has settled; drag is zero at rest)
    np.testing.assert_allclose(thrust, mass * G, rtol=2e-3)
    np.testing.assert_allclose(p.last_command.thrust_n, mass * G, rtol=2e-3)
    assert abs(p.nu[2]) < 0.02 and max(abs(v) for v in p.attitude_frd()[:2]) < 1e-3
    assert p.eta[2] > 2.5 and not p.on_ground


def test_forward_step_response(hovering):
    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.3), h=1.0 / HZ)
    p._s = hovering._s.copy()
    p.cascade.reset(p.velocity_enu, p.eta[3])
    rec: list = []
    _fly(p, (2.0, 0.0, 0.0, 0.0), 8.0, rec)
    u = np.array([r[0] for r in rec])
    t = np.arange(1, len(u) + 1) / HZ
    pitch_frd = np.array([r[5] for r in rec])
    # rise, overshoot (the PI integrator removes the drag slowly)
    assert t[np.argmax(u >= 1.8)] < 1.7
    assert u.max() < 2.0 * 1.12
    assert 1.8 < u[-1] < 2.1
    assert abs(np.array([r[1] for r in rec])).max() < 0.05  # no sideways motion
    assert pitch_frd[: HZ // 2].min() < -0.2  # nose down (FRD pitch < 0) to accelerate
    assert max(abs(r[4]) for r in rec) < 0.02  # no roll
    np.testing.assert_allclose(p.eta[3], hovering.eta[3], atol=0.01)  # heading held


def test_yaw_rate_tracking(hovering):
    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.3), h=1.0 / HZ)
    p._s = hovering._s.copy()
    p.cascade.reset(p.velocity_enu, p.eta[3])
    yaw0 = p.eta[3]
    rec: list = []
    _fly(p, (0.0, 0.0, 0.0, 0.8), 3.0, rec)
    omega = np.array([r[3] for r in rec])
    np.testing.assert_allclose(omega[HZ:], 0.8, atol=0.02)  # after 1 s
    # the heading advanced by the integral of the rate, and the NED yaw rate is the ENU one negated
    np.testing.assert_allclose(frames.wrap_pi(p.eta[3] - yaw0), frames.wrap_pi(np.sum(omega) / HZ), atol=0.01)
    np.testing.assert_allclose(p.attitude_frd()[5], -omega[-1], atol=0.05)
    assert abs(p.nu[2]) < 0.05  # altitude held while yawing


def test_mean_wind_is_leaned_into_and_rejected():
    wind = WindSpec(mean_enu_m_s=(3.0, 0.0, 0.0))
    p = _airborne(wind=wind)
    x_before = p.eta[0]
    _fly(p, (0.0, 0.0, 0.0, 0.0), 15.0)
    # the velocity loop's integrator holds the ground velocity at zero against the wind
    assert np.linalg.norm(p.velocity_enu) < 0.05
    assert p.eta[0] > x_before - 0.5 and p.eta[0] > 0.1  # pushed downwind (east) at first, not back
    # the horizontal thrust balances the drag RotorPy computes at the 3 m/s airspeed (independent figure)
    rot = p.rotation
    body_air = rot.T @ (p.velocity_enu - np.array(wind.mean_enu_m_s))
    force_body, _ = p._mr.compute_body_wrench(np.zeros(3), p.rotor_speeds_rad_s, body_air)
    thrust_n = p._k_eta * float(np.sum(p.rotor_speeds_rad_s**2))
    drag_enu = rot @ (force_body - np.array([0.0, 0.0, thrust_n]))
    assert 0.8 < drag_enu[0] < 1.6  # drag pushes east
    np.testing.assert_allclose((rot @ force_body)[:2], 0.0, atol=0.05)  # thrust balances it (net ~ 0)
    tilt_toward_west = -rot[0, 2]
    assert tilt_toward_west > 0.03  # leaning into the wind


def test_midpoint_integration_matches_rotorpy_step(hovering):
    """Our fixed-step integration of RotorPy's derivative vs RotorPy's own adaptive step."""
    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.0), h=1.0 / HZ)
    s = hovering._s.copy()
    s[10:13] = (0.3, -0.2, 0.5)
    rotors = np.array([650.0, 720.0, 700.0, 690.0])
    ours = s.copy()
    for _ in range(HZ // 2):
        ours = p._integrate(ours, rotors, 1.0 / HZ)
    mr = p._mr
    mr.integrator_kwargs = {"method": "RK45", "rtol": 1e-9, "atol": 1e-9}
    state = mr._unpack_state(s.copy())
    theirs = mr.step(state, {"cmd_motor_speeds": rotors}, 0.5)
    # 0.5 s of a tumbling start: positions within 2 mm, velocities within 1 cm/s
    np.testing.assert_allclose(ours[0:3], theirs["x"], atol=2e-3)
    np.testing.assert_allclose(ours[3:6], theirs["v"], atol=1e-2)
    np.testing.assert_allclose(ours[16:20], theirs["rotor_speeds"], rtol=1e-3)


def test_cascade_respects_tilt_speed_acceleration_and_jerk_limits():
    lim = Limits()
    c = Cascade(1.0, 20.0, lim)
    rot, vel = np.eye(3), np.zeros(3)
    dt = 1.0 / HZ
    refs, accs, tilts = [], [], []
    for _ in range(3 * HZ):
        cmd = c.step((15.0, 0.0, 6.0, 0.0), rot, vel, dt)
        refs.append(cmd.vel_sp_enu_m_s)
        accs.append(c.acc_ref.copy())
        thrust_dir = cmd.acc_sp_enu_m_s2 + np.array([0.0, 0.0, G])
        tilts.append(math.acos(thrust_dir[2] / np.linalg.norm(thrust_dir)))
    refs, accs = np.array(refs), np.array(accs)
    assert max(tilts) <= lim.tilt_max_rad + 1e-9
    assert refs[:, 2].max() <= lim.vel_up_max_m_s + 1e-9  # 6 m/s asked, 3 m/s allowed
    assert np.hypot(refs[:, 0], refs[:, 1]).max() <= lim.vel_hor_max_m_s + 1e-9
    assert np.abs(accs[:, 0]).max() <= lim.acc_hor_max_m_s2 + 1e-9
    assert accs[:, 2].max() <= lim.acc_up_max_m_s2 + 1e-9
    assert np.abs(np.diff(accs, axis=0)).max() <= lim.jerk_max_m_s3 * dt + 1e-9


def test_shaper_reaches_setpoint_without_overshoot():
    c = Cascade(1.0, 20.0)
    for _ in range(4 * HZ):
        c._shape(np.array([2.0, -1.0, 0.5]), 1.0 / HZ)
        assert c.vel_ref[0] <= 2.0 and c.vel_ref[1] >= -1.0 and c.vel_ref[2] <= 0.5
    np.testing.assert_allclose(c.vel_ref, [2.0, -1.0, 0.5], atol=1e-9)


def test_attitude_from_thrust_and_yaw():
    rot = attitude_from_thrust_yaw(np.array([1.0, -0.5, 9.0]), 0.7)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rot[:, 2], np.array([1.0, -0.5, 9.0]) / np.linalg.norm([1.0, -0.5, 9.0]), atol=1e-12)
    # heading: body x projected on the ground points along yaw
    np.testing.assert_allclose(math.atan2(rot[1, 0], rot[0, 0]), 0.7, atol=0.05)


def test_attitude_frd_matches_an_independent_frame_change(hovering):
    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.0), h=1.0 / HZ)
    p._s = hovering._s.copy()
    roll, pitch, yaw = 0.2, -0.3, 1.1  # ENU/FLU, ZYX
    cz, sz, cy, sy, cx, sx = (
        math.cos(yaw),
        math.sin(yaw),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(roll),
        math.sin(roll),
    )
    r_enu_flu = (
        np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    )
    w, x, y, z = _quat_wxyz(r_enu_flu)
    p._s[6:10] = (x, y, z, w)
    p._s[10:13] = (0.1, 0.2, 0.3)
    enu_to_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_to_frd = np.diag([1.0, -1.0, -1.0])
    r_ned_frd = enu_to_ned @ r_enu_flu @ flu_to_frd
    got = p.attitude_frd()
    np.testing.assert_allclose(got[:3], euler_zyx(r_ned_frd), atol=1e-9)
    np.testing.assert_allclose(got[3:], flu_to_frd @ np.array([0.1, 0.2, 0.3]), atol=1e-12)
    # the quaternion the loop sends rotates FRD into NED as r_ned_frd does
    np.testing.assert_allclose(_rot_wxyz(frames.quaternion_ned_from_euler(*got[:3])), r_ned_frd, atol=1e-9)


def test_mixer_gives_up_yaw_before_roll_and_pitch():
    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.0), h=1.0 / HZ)
    mixer: Mixer = p.mixer
    alloc = p._mr.f_to_TM
    moments = np.array([0.4, -0.3, 2.0])  # far more yaw than the rotors can give
    f = mixer.rotor_thrusts(10.0, moments)
    assert f.min() >= 0 and f.max() <= mixer.f_max
    got = alloc @ f
    np.testing.assert_allclose(got[:3], [10.0, 0.4, -0.3], atol=1e-9)  # thrust, roll and pitch kept
    assert 0 < got[3] < 2.0  # yaw reduced, same sign
    small = alloc @ mixer.rotor_thrusts(10.0, np.array([0.01, 0.0, 0.005]))
    np.testing.assert_allclose(small, [10.0, 0.01, 0.0, 0.005], atol=1e-9)  # unsaturated: exact


def test_ground_rest_and_fall():
    p = RigidBodyPlant((1.0, 2.0, 0.0, 0.4), h=1.0 / HZ)
    _fly(p, (0.5, 0.0, 0.0, 0.3), 1.0)  # armed, no climb: stays put
    assert p.on_ground and p.eta[:2] == (1.0, 2.0)
    np.testing.assert_allclose(p.eta[3], 0.4, atol=1e-12)
    q = _airborne(4.0)
    z0 = q.eta[2]
    for _ in range(HZ // 2):
        q.step((0.0, 0.0, 0.0, 0.0), None, motors_on=False)
    # motors off: free fall after the rotors spin down (tau 0.05 s); 0.5 s of g would be 1.2 m
    assert 0.7 < z0 - q.eta[2] < 1.3 and q.nu[2] < -3.0


def test_dryden_intensity_mean_and_seed():
    spec = WindSpec((2.0, 1.0, 0.0), (1.0, 0.7, 0.4), altitude_m=10.0, seed=4)
    w = DrydenWind(spec, 1.0 / 50)
    samples = np.array([w.sample() for _ in range(50 * 1500)])
    along = np.array([2.0, 1.0]) / math.hypot(2.0, 1.0)
    gust = samples - np.array(spec.mean_enu_m_s)
    u = gust[:, :2] @ along
    v = gust[:, :2] @ np.array([-along[1], along[0]])
    # stationary std = sigma by construction; 1500 s holds ~60 of the longest time constants: 15 %
    np.testing.assert_allclose([u.std(), v.std(), gust[:, 2].std()], spec.sigma_m_s, rtol=0.15)
    np.testing.assert_allclose(samples.mean(axis=0), spec.mean_enu_m_s, atol=0.3)
    again = DrydenWind(spec, 1.0 / 50)
    np.testing.assert_array_equal(np.array([again.sample() for _ in range(100)]), samples[:100])
    # the vertical gusts are shorter than the horizontal ones (L_w = h < L_u): lag-1 s correlation
    corr = [np.corrcoef(x[:-50], x[50:])[0, 1] for x in (u, gust[:, 2])]
    assert corr[0] > corr[1]
    assert length_scales_m(10.0)[2] == pytest.approx(10.0)
    calm = DrydenWind(WindSpec((1.0, 0.0, 0.0)), 0.01)
    np.testing.assert_array_equal(calm.sample(), [1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--wind-mean", "1,2"], "--wind-mean: expected 3 components"),
        (["--wind-mean", "1,x,0"], "--wind-mean: expected numbers"),
        (["--wind-mean", "1,nan,0"], "not a finite number"),
        (["--wind-mean", "40,0,0"], "beyond 30 m/s"),
        (["--wind-turbulence", "-0.5"], "intensities must be >= 0"),
        (["--wind-turbulence", "1,2"], "--wind-turbulence: expected 3 components (or one)"),
        (["--wind-altitude", "0"], "altitude"),
    ],
)
def test_wind_options_are_validated(argv, message):
    ap = argparse.ArgumentParser()
    add_args(ap)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        wind_from_args(ap.parse_args(["--physics", "rigid-body", *argv]))


def test_wind_options_need_the_rigid_body():
    ap = argparse.ArgumentParser()
    add_args(ap)
    with pytest.raises(ValueError, match="--wind-turbulence needs --physics rigid-body"):
        wind_from_args(ap.parse_args(["--wind-turbulence", "1"]))
    spec = wind_from_args(
        ap.parse_args(["--physics", "rigid-body", "--wind-mean", "3,-1,0", "--wind-turbulence", "0.8"])
    )
    assert spec.mean_enu_m_s == (3.0, -1.0, 0.0) and spec.sigma_m_s == (0.8, 0.8, 0.8)


def test_equivalent_params_give_unit_gain():
    assert equivalent_params().steady_gain == (1.0, 1.0, 1.0, 1.0)


def _quat_wxyz(r: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    return w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)


def _rot_wxyz(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_missing_extra_names_it(monkeypatch):
    import sys

    from sitl_plant.rigid_body import MissingExtra

    monkeypatch.setitem(sys.modules, "rotorpy", None)  # import rotorpy now raises ImportError
    monkeypatch.setitem(sys.modules, "rotorpy.vehicles", None)
    with pytest.raises(MissingExtra, match=r"\.\[sixdof\]"):
        RigidBodyPlant()


def test_cli_refuses_bad_wind_before_opening_sockets(capsys):
    from sitl_plant.cli import main

    assert main(["--wind-mean", "1,0,0"]) == 2
    assert "--wind-mean needs --physics rigid-body" in capsys.readouterr().err
    assert main(["--physics", "rigid-body", "--wind-turbulence", "inf"]) == 2
    assert "not a finite number" in capsys.readouterr().err


def test_loop_streams_the_real_tilt(hovering):
    from sitl_plant.loop import LoopConfig, SimLoop
    from sitl_plant.modes import Options, Vehicle

    p = RigidBodyPlant((0.0, 0.0, 0.0, 0.3), h=1.0 / HZ)
    p._s = hovering._s.copy()
    p.cascade.reset(p.velocity_enu, p.eta[3])
    _fly(p, (0.0, 1.5, 0.0, 0.0), 0.3)  # accelerating to the left: rolls left
    eq = equivalent_params()
    loop = SimLoop(
        p, Vehicle(Options(), eq.steady_gain, xi=eq.xi), lambda t: (0.0,) * 4, [], [], clock=None, config=LoopConfig()
    )
    att = loop.messages.build(30, 1.0)  # ATTITUDE
    roll, pitch, *_ = p.attitude_frd()
    assert att.roll == pytest.approx(roll) and att.pitch == pytest.approx(pitch)
    assert att.roll < -0.1  # FRD: left wing down is negative roll
    q = loop.messages.build(31, 1.0)  # ATTITUDE_QUATERNION
    np.testing.assert_allclose(_rot_wxyz((q.q1, q.q2, q.q3, q.q4))[2, 2], math.cos(roll) * math.cos(pitch), atol=1e-6)
