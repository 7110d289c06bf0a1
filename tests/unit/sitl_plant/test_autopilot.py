"""The persona's own loops: take-off spool/ramp, hold and land against the paper's disturbance."""

import math

import pytest

from flightspec import load_scenario, load_vehicle
from sitl_plant import modes
from sitl_plant.autopilot import PositionLoop, diagonal_inertia
from sitl_plant.modes import Mode, Options, Persona, Vehicle
from sitl_plant.physics import Params, Plant
from tests.conftest import CONFIG

NAN = math.nan
XI = load_vehicle(CONFIG / "m100.toml").xi
GAIN = Params(XI).steady_gain
DIST = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance


def _dist(t):
    return tuple(float(v) for v in DIST.value(t))


def _p(*v):
    return tuple(v) + (NAN,) * (7 - len(v))


def _sim(v, plant, seconds, t, disturbed=True, each=None):
    for _ in range(int(round(seconds / plant.h))):
        mu, motors = v.mu(plant.eta, plant.h, plant.nu)
        plant.step(mu, t if disturbed else None, _dist, motors_on=motors)
        t += plant.h
        v.update(t, plant.eta, plant.on_ground, plant.nu, plant.mu_effective)
        if each is not None:
            each()
    return t


def test_velocity_loop_places_the_poles_it_claims():
    loop = PositionLoop(GAIN, diagonal_inertia(XI))
    for m, c, kv, ki in zip(diagonal_inertia(XI), GAIN, loop.kv, loop.ki):
        # M s^2 + (C + kv) s + ki: natural frequency 4 rad/s, damping 0.8
        assert math.sqrt(ki / m) == pytest.approx(4.0) and (c + kv) / (2 * math.sqrt(ki * m)) == pytest.approx(0.8)


def test_offboard_climb_spools_then_ramps_as_on_px4():
    """PX4 SIH, arm in OFFBOARD with 1.5 m/s up: 4 m after 5.4 s (1 s spool-up, 3 s ramp)."""
    v = Vehicle(Options(), GAIN, xi=XI)
    plant = Plant(Params(XI))
    v.setpoint_message(8, 1479, (0, 0, 0), (0, 0, -1.5), 0, 0, 0.0)
    assert v.command(modes.CMD_ARM_DISARM, _p(1), 0.0) == modes.ACCEPTED
    v.command(modes.CMD_DO_SET_MODE, _p(1, 6), 0.0)
    t, t_4m, z_at_1s = 0.0, None, None
    while t < 7.0:
        v.setpoint_message(8, 1479, (0, 0, 0), (0, 0, -1.5), 0, 0, t)
        t = _sim(v, plant, 0.05, t, disturbed=False)
        if z_at_1s is None and t >= 0.99:
            z_at_1s = plant.eta[2]
        if t_4m is None and plant.eta[2] >= 4.0:
            t_4m = t
    print(f"offboard 1.5 m/s climb: 4 m after {t_4m:.2f} s (real PX4 SIH: 5.4 s)")
    assert z_at_1s == 0.0  # spooling up: still on the ground
    assert t_4m == pytest.approx(5.4, abs=0.3)


def _handed_back(persona, hold_mode_numbers, t_handback):
    """Fly OFFBOARD/GUIDED at 5 m with a disturbance-cancelling companion until t_handback, then hand back."""
    v = Vehicle(Options(persona=persona), GAIN, (0, 0, 0, 0), xi=XI)
    plant = Plant(Params(XI), (0, 0, 5, 0), h=1 / 200)  # the coarsest step the plant allows (speed)
    v.update(0.0, plant.eta, False)
    v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)
    tracking = (6, 0) if persona is Persona.PX4 else (4, 0)
    if persona is Persona.PX4:
        v.setpoint_message(8, 1479, (0, 0, 0), (0, 0, 0), 0, 0, 0.0)
    v.command(modes.CMD_DO_SET_MODE, _p(1, *tracking), 0.0)
    t = 0.0
    while t < t_handback:
        x, y, z, psi = plant.eta
        d = _dist(t)
        ul = math.cos(psi) * -x + math.sin(psi) * -y
        um = -math.sin(psi) * -x + math.cos(psi) * -y
        mu = (GAIN[0] * ul - d[0], GAIN[1] * um - d[1], GAIN[2] * (5 - z) - d[2], -GAIN[3] * psi - d[3])
        v.setpoint_message(8, 1479, (0, 0, 0), (mu[0], -mu[1], -mu[2]), 0, -mu[3], t)
        t = _sim(v, plant, 1 / 30, t)
    if hold_mode_numbers is None:  # ArduPilot: GUIDED zero velocity
        v.setpoint_message(1, 3527, (0, 0, 0), (0, 0, 0), 0, 0, t)
    else:
        assert v.command(modes.CMD_DO_SET_MODE, _p(1, *hold_mode_numbers), t) == modes.ACCEPTED
    return v, plant, t


@pytest.mark.slow
@pytest.mark.parametrize(
    "persona,hold,t_handback",
    [(Persona.PX4, (4, 3), 8.0), (Persona.ARDUPILOT, (17, 0), 22.0), (Persona.ARDUPILOT, None, 12.0)],
    ids=["px4-loiter", "ardupilot-brake", "ardupilot-guided-zero"],
)
def test_hold_after_hand_back_within_half_a_metre_for_60_s(persona, hold, t_handback):
    """The x steps (5..25 s) and the yaw sign flip (~39 s) of eq. (41) all hit during the hold."""
    v, plant, t = _handed_back(persona, hold, t_handback)
    start = plant.eta[:3]
    worst = [0.0]

    def track():
        worst[0] = max(worst[0], math.dist(plant.eta[:3], start))

    _sim(v, plant, 60.0, t, each=track)
    print(f"{persona.value} hold {hold} from t={t_handback:g} s: worst {worst[0]:.3f} m from the hand-back point")
    assert v.armed and v.mode is not Mode.OFFBOARD
    assert worst[0] < 0.5


def test_land_against_the_disturbance_then_disarm():
    v = Vehicle(Options(), GAIN, (0, 0, 0, 0), xi=XI)
    plant = Plant(Params(XI), (1.0, 2.0, 8.0, 0.3))
    v.update(0.0, plant.eta, False)
    v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)
    assert v.command(modes.CMD_NAV_LAND, _p(), 0.0) == modes.ACCEPTED
    rates = []
    t = _sim(v, plant, 6.0, 0.0, each=lambda: rates.append(plant.nu[2]))
    assert sum(rates[-300:]) / 300 == pytest.approx(-0.7, abs=0.05)  # MPC_LAND_SPEED, d_z ~ 2 rejected
    _sim(v, plant, 12.0, t)
    assert plant.on_ground and not v.armed
    assert math.hypot(plant.eta[0] - 1.0, plant.eta[1] - 2.0) < 0.3


def test_ardupilot_loiter_without_rc_descends_and_disarms():
    """Real ArduCopter: LOITER with no pilot throttle descends at 2.5 m/s to the ground."""
    v = Vehicle(Options(persona=Persona.ARDUPILOT), GAIN, (0, 0, 0, 0), xi=XI)
    plant = Plant(Params(XI), (0.0, 0.0, 10.0, 0.0))
    v.update(0.0, plant.eta, False)
    v.command(modes.CMD_ARM_DISARM, _p(1, 21196), 0.0)
    v.command(modes.CMD_DO_SET_MODE, _p(1, 5), 0.0)
    t = _sim(v, plant, 2.0, 0.0, disturbed=False)
    assert plant.nu[2] == pytest.approx(-2.5, abs=0.1)
    _sim(v, plant, 16.0, t, disturbed=False)
    assert plant.on_ground and not v.armed
