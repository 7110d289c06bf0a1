import math

import pytest

from flightspec import load_vehicle
from sitl_plant import modes, physics
from sitl_plant.modes import Mode, Options, Persona, Vehicle
from sitl_plant.physics import Params
from tests.conftest import CONFIG

NAN = math.nan
XI = load_vehicle(CONFIG / "m100.toml").xi
GAIN = Params(XI).steady_gain
AIR = (0.0, 0.0, 5.0, 0.0)


def _p(*v):
    return tuple(v) + (NAN,) * (7 - len(v))


def _vehicle(persona=Persona.PX4, **kw):
    return Vehicle(Options(persona=persona, **kw), GAIN, xi=XI)


def _sp(v, now, frame=8, mask=1479, vel=(1.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0):
    return v.setpoint_message(frame, mask, (0.0, 0.0, 0.0), vel, yaw, yaw_rate, now)


def test_px4_custom_mode_packing():
    assert modes.px4_custom_mode(6, 0) == 0x00060000 and modes.px4_custom_mode(4, 3) == 0x03040000


def test_px4_offboard_accepted_disarmed_refused_at_arming_until_one_fresh_setpoint():
    """As on PX4: OFFBOARD is ACCEPTED while disarmed without a stream; arming is then
    TEMPORARILY_REJECTED until a setpoint is fresh; armed, OFFBOARD needs a fresh setpoint."""
    v = _vehicle()
    assert v.command(modes.CMD_DO_SET_MODE, _p(1, 6, 0), 0.0) == modes.ACCEPTED
    assert v.mode is Mode.OFFBOARD and v.base_mode == 1 and v.system_status == modes.STATE_UNINIT
    assert v.command(modes.CMD_ARM_DISARM, _p(1), 0.1) == modes.TEMPORARILY_REJECTED and not v.armed
    assert _sp(v, 1.0) is None
    assert v.command(modes.CMD_ARM_DISARM, _p(1), 1.01) == modes.ACCEPTED
    assert v.base_mode == 145  # armed in OFFBOARD: 128 | 16 | 1
    v2 = _vehicle()
    v2.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    _sp(v2, 0.0)
    assert v2.command(modes.CMD_DO_SET_MODE, _p(1, 6, 0), 1.5) == modes.TEMPORARILY_REJECTED  # armed, stale
    assert v2.command(modes.CMD_DO_SET_MODE, _p(129, 6, NAN), 1.5) == modes.TEMPORARILY_REJECTED
    _sp(v2, 1.6)
    assert v2.command(modes.CMD_DO_SET_MODE, _p(129, 6, NAN), 1.61) == modes.ACCEPTED  # p1 flags, p3 NaN
    assert v2.custom_mode == 0x00060000
    assert v2.command(modes.CMD_DO_SET_MODE, _p(0, 6, 0), 1.7) == modes.DENIED  # custom bit not set


def test_offboard_loss_failsafe_rtl_by_default_hold_and_land_options():
    for failsafe, expect in (("rtl", Mode.RTL), ("hold", Mode.LOITER), ("land", Mode.LAND)):
        v = _vehicle(failsafe=failsafe, offboard_timeout_s=1.0)
        v.update(0.0, AIR, on_ground=False)
        _sp(v, 0.0)
        v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)  # forced: armed in the air
        assert v.command(modes.CMD_DO_SET_MODE, _p(1, 6), 0.0) == modes.ACCEPTED
        v.update(1.0, AIR, False)
        assert v.mode is Mode.OFFBOARD
        v.update(1.004, AIR, False)
        assert v.mode is expect and v.failsafe and v.system_status == modes.STATE_CRITICAL
        assert any("Failsafe" in text for _, text in v.events) and v.changed


def test_nan_params_never_crash_and_takeoff_default_altitude():
    v = _vehicle()
    assert v.command(modes.CMD_ARM_DISARM, _p(NAN), 0.0) == modes.DENIED
    assert v.command(modes.CMD_DO_SET_MODE, _p(NAN, NAN), 0.0) == modes.DENIED
    assert v.command(modes.CMD_NAV_TAKEOFF, _p(), 0.0) == modes.TEMPORARILY_REJECTED  # disarmed
    assert v.command(modes.CMD_ARM_DISARM, _p(1), 0.0) == modes.ACCEPTED
    assert v.command(modes.CMD_NAV_TAKEOFF, _p(), 0.0) == modes.ACCEPTED
    assert v.mode is Mode.TAKEOFF and v.takeoff_alt_m == 2.5
    assert v.command(modes.CMD_NAV_TAKEOFF, _p(NAN, NAN, NAN, NAN, NAN, NAN, 488.0 + 4.0), 0.0) == modes.ACCEPTED
    assert v.takeoff_alt_m == pytest.approx(4.0)  # PX4: p7 is AMSL
    assert v.command(9999, _p(), 0.0) == modes.UNSUPPORTED


def test_arm_disarm_rules():
    v = _vehicle()
    v.update(0.0, AIR, on_ground=False)
    assert v.command(modes.CMD_ARM_DISARM, _p(1), 0.0) == modes.DENIED  # not landed
    assert v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0) == modes.ACCEPTED  # forced
    assert v.command(modes.CMD_ARM_DISARM, _p(0), 0.0) == modes.DENIED  # in the air
    assert v.command(modes.CMD_ARM_DISARM, _p(0, 21196), 0.0) == modes.ACCEPTED  # kill
    assert not v.armed


@pytest.mark.parametrize("frame,ok", [(1, True), (8, True), (7, False), (9, False), (12, False)])
def test_px4_frames(frame, ok):
    assert (_sp(_vehicle(), 0.0, frame=frame) is None) == ok


@pytest.mark.parametrize(
    "vel,yaw_rate,kind",
    [
        ((NAN, 0, 0), 0.0, "nan_setpoint"),
        ((0, math.inf, 0), 0.0, "nan_setpoint"),
        ((100.0, 0, 0), 0.0, "absurd_setpoint"),
        ((1, 0, 0), 50.0, "absurd_setpoint"),
    ],
)
def test_bad_values_rejected_not_stored(vel, yaw_rate, kind):
    v = _vehicle()
    assert _sp(v, 0.0, vel=vel, yaw_rate=yaw_rate) == kind and v.setpoint is None


def test_body_ned_velocity_is_mu_and_local_ned_is_rotated():
    v = _vehicle()
    _sp(v, 0.0, vel=(1.0, 0.5, -0.3), yaw_rate=0.2)
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    v.command(modes.CMD_DO_SET_MODE, _p(1, 6), 0.0)
    v.update(0.0, AIR, False)
    mu, motors = v.mu((0.0, 0.0, 5.0, 1.0), 1 / 300)
    assert motors and mu == pytest.approx((1.0, -0.5, 0.3, -0.2))  # [vx, -vy, -vz, -yaw_rate]
    # LOCAL_NED: north 1 m/s with the vehicle facing east (psi_enu 0) is body-left
    _sp(v, 0.0, frame=1, vel=(1.0, 0.0, 0.0))
    mu, _ = v.mu((0.0, 0.0, 5.0, 0.0), 1 / 300)
    assert mu == pytest.approx((0.0, 1.0, 0.0, 0.0), abs=1e-12)
    assert _sp(v, 0.0, mask=0b110111111111) == "bad_type_mask"  # no position, no velocity


def test_ardupilot_guided_rules_and_guid_timeout():
    v = _vehicle(Persona.ARDUPILOT)
    assert v.custom_mode == 0  # STABILIZE
    assert _sp(v, 0.0, mask=3527) == "ignored_not_guided"
    assert v.command(modes.CMD_DO_SET_MODE, _p(1, 4), 0.0) == modes.ACCEPTED and v.custom_mode == 4
    assert v.command(modes.CMD_NAV_TAKEOFF, _p(0, 0, 0, 0, 0, 0, 3.0), 0.0) == modes.TEMPORARILY_REJECTED
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    assert _sp(v, 0.0, mask=3527) == "ignored_landed"
    assert v.command(modes.CMD_NAV_TAKEOFF, _p(0, 0, 0, 0, 0, 0, 3.0), 0.0) == modes.ACCEPTED
    assert v.landed_state == modes.LANDED_TAKEOFF
    v.update(1.0, (0.0, 0.0, 3.0, 0.0), False)
    assert v.guided_sub == "hold"
    assert _sp(v, 1.0, frame=9, mask=3527) is None  # BODY_OFFSET_NED accepted
    assert _sp(v, 1.0, frame=3, mask=3527) == "bad_frame" and v.setpoint.kind == "stop"  # others stop it
    _sp(v, 2.0, mask=3527)
    v.update(4.9, (0.0, 0.0, 3.0, 0.0), False)
    assert v.guided_sub == "setpoint"
    v.update(5.01, (0.0, 0.0, 3.0, 0.0), False)  # > GUID_TIMEOUT (3 s)
    assert v.guided_sub == "hold" and v.setpoint is None


def test_land_disarms_after_touchdown():
    v = _vehicle()
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    v.update(0.0, AIR, False)
    assert v.command(modes.CMD_NAV_LAND, _p(), 0.0) == modes.ACCEPTED
    assert v.landed_state == modes.LANDED_LANDING
    v.update(10.0, (0.0, 0.0, 0.0, 0.0), True)
    v.update(11.9, (0.0, 0.0, 0.0, 0.0), True)
    assert v.armed
    v.update(12.0, (0.0, 0.0, 0.0, 0.0), True)
    assert not v.armed and v.landed_state == modes.LANDED_ON_GROUND


def test_heartbeat_flags_are_bits():
    v = _vehicle()
    assert v.base_mode & modes.FLAG_CUSTOM and not v.base_mode & modes.FLAG_ARMED
    assert v.system_status == modes.STATE_STANDBY
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    assert v.base_mode & modes.FLAG_ARMED and v.system_status == modes.STATE_ACTIVE


def _sim(v, plant, seconds, t0=0.0, disturbance=None):
    t = t0
    peak = plant.eta[2]
    for _ in range(int(round(seconds / plant.h))):
        mu, motors = v.mu(plant.eta, plant.h, plant.nu)
        plant.step(mu, None if disturbance is None else t, disturbance or physics.no_disturbance, motors_on=motors)
        t += plant.h
        v.update(t, plant.eta, plant.on_ground, plant.nu, plant.mu_effective)
        peak = max(peak, plant.eta[2])
    return t, peak


def test_takeoff_bounded_climb_small_overshoot_and_land_rate():
    from sitl_plant.physics import Plant

    v = _vehicle()
    plant = Plant(Params(XI))
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    v.command(modes.CMD_NAV_TAKEOFF, _p(), 0.0)
    t, _ = _sim(v, plant, 1.0)
    assert plant.on_ground  # spooling up (MPC_SPOOLUP_TIME 1 s)
    t, _ = _sim(v, plant, 3.0, t)
    assert 0 < plant.nu[2] <= 1.5 * 1.02  # MPC_TKO_SPEED bound
    t, peak = _sim(v, plant, 9.0, t)
    assert v.mode is Mode.LOITER  # takeoff done -> hold
    assert plant.eta[2] == pytest.approx(2.5, abs=0.05) and peak < 2.5 * 1.05
    v.command(modes.CMD_NAV_LAND, _p(), t)
    t, _ = _sim(v, plant, 2.0, t)
    assert plant.nu[2] == pytest.approx(-0.7, abs=0.02)  # MPC_LAND_SPEED
    t, _ = _sim(v, plant, 6.0, t)
    assert plant.on_ground and not v.armed  # touched down, disarmed after 2 s


def test_hold_brakes_without_swinging_back():
    from sitl_plant.physics import Plant

    v = _vehicle(offboard_timeout_s=0.5, failsafe="hold")
    plant = Plant(Params(XI), (0.0, 0.0, 5.0, 0.0))
    v.update(0.0, plant.eta, False)
    v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)
    _sp(v, 0.0, vel=(1.0, 0.0, 0.0))
    v.command(modes.CMD_DO_SET_MODE, _p(1, 6), 0.0)
    t = 0.0
    for _ in range(16):  # 4 s streaming at 4 Hz: ~1.68 m/s east
        _sp(v, t, vel=(1.0, 0.0, 0.0))
        t, _ = _sim(v, plant, 0.25, t)
    assert v.mode is Mode.OFFBOARD and plant.nu[0] > 1.5
    t, _ = _sim(v, plant, 0.51, t)  # the stream stops: offboard lost
    assert v.mode is Mode.LOITER and v.failsafe
    x_lost = plant.eta[0]
    xs = []
    for _ in range(10):
        t, _ = _sim(v, plant, 1.0, t)
        xs.append(plant.eta[0])
    assert max(xs) - xs[-1] < 0.25 and abs(plant.nu[0]) < 0.05  # little swing back, at rest
    assert 1.0 < xs[-1] - x_lost < 3.0  # braked over ~ the stopping distance


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
def test_rtl_returns_to_the_spawn_point_and_lands(persona):
    from sitl_plant.physics import Plant

    v = Vehicle(Options(persona=persona), GAIN, (2.0, -3.0, 0.0, 0.0), xi=XI)
    plant = Plant(Params(XI), (8.0, 4.0, 6.0, 0.5))
    v.update(0.0, plant.eta, False)
    v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)
    assert v.command(modes.CMD_NAV_RTL, _p(), 0.0) == modes.ACCEPTED
    _sim(v, plant, 40.0)
    assert plant.on_ground and not v.armed
    assert math.hypot(plant.eta[0] - 2.0, plant.eta[1] + 3.0) < 0.3


def test_ardupilot_guid_timeout_set_by_param_set_is_honoured():
    v = _vehicle(Persona.ARDUPILOT)
    v.command(modes.CMD_DO_SET_MODE, _p(1, 4), 0.0)
    v.command(modes.CMD_ARM_DISARM, _p(1), 0.0)
    v.command(modes.CMD_NAV_TAKEOFF, _p(0, 0, 0, 0, 0, 0, 3.0), 0.0)
    v.update(1.0, (0.0, 0.0, 3.0, 0.0), False)
    v.stream.guided_timeout_s = 1.0  # what MavlinkHandlers does on PARAM_SET GUID_TIMEOUT
    _sp(v, 2.0, mask=3527)
    v.update(2.9, (0.0, 0.0, 3.0, 0.0), False)
    assert v.guided_sub == "setpoint"
    v.update(3.01, (0.0, 0.0, 3.0, 0.0), False)  # > 1 s, well short of the 3 s option
    assert v.guided_sub == "hold" and v.setpoint is None
