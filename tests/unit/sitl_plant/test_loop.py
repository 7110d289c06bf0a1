"""SimLoop with a fake clock and in-memory links: no sockets, no sleeping."""

import csv
import io
import math

import pytest

from flightspec import load_scenario, load_vehicle
from sitl_plant.endpoint import Link, Received, mavlink
from sitl_plant.loop import PREFETCH_S, LoopConfig, SimLoop, WallClock
from sitl_plant.modes import Options, Persona, Vehicle
from sitl_plant.physics import Params, Plant
from tests.conftest import CONFIG

NAN = math.nan
XI = load_vehicle(CONFIG / "m100.toml").xi
DIST = load_scenario(CONFIG / "scenarios" / "paper.toml").disturbance


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def wait(self, socks, timeout):
        self.t += max(timeout, 1e-4)
        return []


class FakeLink(Link):
    def __init__(self, name="fake"):
        super().__init__(name, 1, 1)
        self.inbox: list = []
        self.out: list = []
        self.peer = ("127.0.0.1", 1)

    def fileno_list(self):
        return []

    def receive(self, ready):
        items, self.inbox = self.inbox, []
        return [Received(self, self.peer, m) for m in items]

    def send(self, msg, addr=None):
        self.encode(msg)  # exercise the real encoder (catches bad field values)
        self.out.append(msg)

    def push(self, msg, sysid=9, compid=191):
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        buf = msg.pack(mav)
        self.inbox.extend(self._parse("peer", buf))

    def close(self):
        pass


def _loop(clock="airborne", truth=None, persona=Persona.PX4):
    plant = Plant(Params(XI))
    veh = Vehicle(Options(persona=persona), Params(XI).steady_gain, xi=XI)
    link, gcs = FakeLink("onboard"), FakeLink("gcs")
    dist = lambda t: tuple(float(v) for v in DIST.value(t))
    loop = SimLoop(
        plant,
        veh,
        dist,
        [link],
        [gcs],
        FakeClock(),
        LoopConfig(disturbance_clock=clock),
        truth,
        disturbance_batch=DIST.value,
    )
    return loop, link, gcs


def _cmd(link, cmd, *p):
    link.push(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *(list(p) + [NAN] * (7 - len(p)))))


def _climb(loop, link, until):
    link.push(mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 8, 1479, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, 0))
    _cmd(link, 400, 1)
    _cmd(link, 176, 1, 6, 0)
    t = loop.clock.now()
    while loop.clock.now() < until:
        if loop.clock.now() - t > 0.1:
            t = loop.clock.now()
            link.push(
                mavlink.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 8, 1479, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, 0
                )
            )
        loop.run(until_s=loop.clock.now() + 0.02)


def _types(link, since=0):
    return [m.get_type() for m in link.out[since:]]


def test_px4_acks_to_sender_twice_for_set_mode_heartbeat_only_at_1_hz_events_not_text():
    loop, link, _ = _loop()
    loop.run(until_s=0.5)
    _cmd(link, 400, 1)  # LOITER on the ground, no setpoint: arming is fine
    n = len(link.out)
    loop.step_once()
    acks = [m for m in link.out[n:] if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(400, 0)]
    assert (acks[0].target_system, acks[0].target_component) == (9, 191)
    assert "HEARTBEAT" not in _types(link, n)  # the change waits for the 1 Hz heartbeat, as PX4
    _cmd(link, 176, 1, 6, 0)  # armed, no setpoint: OFFBOARD refused
    n = len(link.out)
    loop.step_once()
    acks = [m for m in link.out[n:] if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(176, 1), (176, 1)]  # two ACKs, as real PX4
    assert "EVENT" in _types(link, n) and "STATUSTEXT" not in _types(link, n)
    loop.run(until_s=10.5)
    hb = [m for m in link.out if m.get_type() == "HEARTBEAT"]
    assert len(hb) == 11 and hb[-1].base_mode == 128 | 29
    modes_ = [m for m in link.out if m.get_type() == "CURRENT_MODE"]
    assert len(modes_) == 6 and modes_[-1].custom_mode == 0x03040000  # 0.5 Hz, AUTO.LOITER


def test_ardupilot_streams_only_heartbeat_until_asked_and_refuses_nan_params():
    loop, link, _ = _loop(persona=Persona.ARDUPILOT)
    loop.run(until_s=3.0)
    assert set(_types(link)) == {"HEARTBEAT"}
    _cmd(link, 511, 32, 100000)  # SET_MESSAGE_INTERVAL p3..p7 NaN: SITL would abort
    n = len(link.out)
    loop.step_once()
    ack = next(m for m in link.out[n:] if m.get_type() == "COMMAND_ACK")
    assert (ack.command, ack.result) == (511, 2)
    assert any(m.get_type() == "STATUSTEXT" and "NaN" in m.text for m in link.out[n:])
    _cmd(link, 511, 32, 100000, 0, 0, 0, 0, 0)  # zeros: accepted, 10 Hz
    link.push(mavlink.MAVLink_request_data_stream_message(1, 1, 10, 4, 1))  # EXTRA1 (ATTITUDE) at 4 Hz
    n = len(link.out)
    loop.run(until_s=5.0)
    counts = {k: _types(link, n).count(k) for k in ("LOCAL_POSITION_NED", "ATTITUDE", "HEARTBEAT")}
    assert counts == {"LOCAL_POSITION_NED": 21, "ATTITUDE": 9, "HEARTBEAT": 2}, counts  # 2 s, the first at once
    _cmd(link, 400, 1, 0, 0, 0, 0, 0, 0)  # arming changes show in a heartbeat at once
    n = len(link.out)
    loop.step_once()
    assert "HEARTBEAT" in _types(link, n)


def test_disturbance_clock_starts_when_airborne_or_at_boot():
    for clock in ("airborne", "boot"):
        loop, link, _ = _loop(clock)
        loop.run(until_s=5.0)  # 5 s idle on the ground: no disturbance
        assert loop.plant.last_d == (0.0, 0.0, 0.0, 0.0) and loop.disturbance_time() is None
        _climb(loop, link, 9.0)  # 1 s spool-up, then the take-off ramp lifts it
        t_dist = loop.disturbance_time()
        assert t_dist is not None
        if clock == "airborne":
            assert (
                t_dist == pytest.approx(loop.t_phys - loop.airborne_t0) and t_dist < 3.05
            )  # lift-off after the 1 s spool-up
        else:
            assert t_dist == pytest.approx(loop.t_phys)
        assert loop.plant.last_d == pytest.approx(tuple(DIST.value(t_dist)), abs=1e-9)


def _scenario_time(link, t_s, name=b"scn_t"):
    link.push(mavlink.MAVLink_named_value_float_message(0, name, t_s))


def test_scenario_clock_starts_at_the_companions_t0_and_holds_it():
    loop, link, _ = _loop("scenario")
    _climb(loop, link, 6.0)
    assert loop.plant.eta[2] > 0.3 and loop.disturbance_time() is None  # flying, clock not started
    assert loop.plant.last_d == (0.0, 0.0, 0.0, 0.0)
    for bad in (NAN, -1.0, math.inf):
        _scenario_time(link, bad)
        loop.step_once()
    _scenario_time(link, 0.0, b"other")
    loop.step_once()
    assert loop.scenario_t0 is None and loop.ignored["bad_scenario_time"] == 3
    _scenario_time(link, 0.0)  # tracking starts now
    loop.step_once()
    t0 = loop.t_phys
    _climb(loop, link, 8.0)
    _scenario_time(link, 5.0)  # a later announcement does not move the clock
    _climb(loop, link, 9.0)
    assert loop.disturbance_time() == pytest.approx(loop.t_phys - t0, abs=1e-9)
    assert loop.plant.last_d == pytest.approx(tuple(DIST.value(loop.disturbance_time())), abs=1e-9)


def test_truth_log_and_gcs_truth_messages():
    buf = io.StringIO()
    loop, link, gcs = _loop(truth=buf)
    _climb(loop, link, 2.0)
    rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert 55 <= len(rows) <= 62  # 30 Hz for 2 s
    assert float(rows[-1]["z_m"]) > 0.5 and rows[-1]["mode"] == "OFFBOARD"
    names = {m.name for m in gcs.out if m.get_type() in ("DEBUG_VECT", "NAMED_VALUE_FLOAT")}
    assert {"DIST_XYZ", "dist_yaw", "TRUE_POS", "true_yaw"} <= names
    assert not [m for m in link.out if m.get_type() in ("DEBUG_VECT", "NAMED_VALUE_FLOAT")]  # not to the companion


def test_request_message_and_set_interval():
    loop, link, _ = _loop()
    _cmd(link, 512, 148)  # AUTOPILOT_VERSION
    _cmd(link, 512, 242)  # HOME_POSITION
    _cmd(link, 512, 99999)  # not produced
    _cmd(link, 511, 32, 200000)  # LOCAL_POSITION_NED 5 Hz
    _cmd(link, 511, NAN, NAN)
    loop.step_once()
    acks = [(m.command, m.result) for m in link.out if m.get_type() == "COMMAND_ACK"]
    assert acks == [(512, 0), (512, 0), (512, 2), (511, 0), (511, 2)]
    types = [m.get_type() for m in link.out]
    assert "AUTOPILOT_VERSION" in types and "HOME_POSITION" in types
    assert loop.outbox.schedulers[id(link)].rate_hz(32) == pytest.approx(5.0)


def test_wall_clock_speedup_scales_time():
    c = WallClock(speedup=10.0)
    import time

    time.sleep(0.05)
    assert 0.45 < c.now() < 1.5
    with pytest.raises(ValueError):
        WallClock(0)


def test_vectorised_disturbance_prefetch_changes_nothing():
    a, link_a, _ = _loop()
    b, link_b, _ = _loop()
    b.disturbance_batch = None  # scalar evaluation at every RK4 stage
    _climb(a, link_a, 4.0)
    _climb(b, link_b, 4.0)
    assert a.plant.state == b.plant.state  # bit-identical: the prefetch hits the same times


def test_disturbance_evaluated_once_per_quarter_second_not_per_wake():
    loop, link, _ = _loop()
    calls = []
    loop.disturbance_batch = lambda ts: (calls.append(len(ts)), DIST.value(ts))[1]
    _climb(loop, link, 4.0)  # ~3 s airborne, one wake every ~20 ms of sim time
    # one call per PREFETCH_S of flight at most (and at least that much per call); one per wake would be ~150
    assert 0 < len(calls) <= 26 and min(calls) >= 3 * int(PREFETCH_S * 300)


def test_sensor_noise_seeded_and_global_position_from_home():
    def sample(seed, noise):
        plant = Plant(Params(XI), (3.0, 4.0, 0.0, 0.0))
        veh = Vehicle(Options(), Params(XI).steady_gain, xi=XI)
        cfg = LoopConfig(noise=noise, seed=seed, home=(47.0, 8.0, 500.0))
        loop = SimLoop(plant, veh, lambda t: (0.0,) * 4, [], [], FakeClock(), cfg)
        return [loop.messages.build(32, t / 10) for t in range(5)], loop.messages.build(33, 1.0)

    clean, gpi = sample(1, (0.0, 0.0, 0.0, 0.0))
    assert all((m.x, m.y, m.z) == (4.0, 3.0, 0.0) for m in clean)  # NED north = y, east = x
    assert gpi.lat > 47.0 * 1e7 and gpi.lon > 8.0 * 1e7 and gpi.alt == 500000 and gpi.hdg == 9000
    noisy_a, _ = sample(1, (0.1, 0.05, 0.01, 0.01))
    noisy_b, _ = sample(1, (0.1, 0.05, 0.01, 0.01))
    noisy_c, _ = sample(2, (0.1, 0.05, 0.01, 0.01))
    xs = [m.x for m in noisy_a]
    assert xs == [m.x for m in noisy_b] and xs != [m.x for m in noisy_c]  # reproducible per seed
    assert 0 < max(abs(x - 4.0) for x in xs) < 0.5


def test_position_target_reports_the_followed_setpoint_in_local_ned():
    loop, link, _ = _loop()
    assert loop.messages.build(85, 0.0) is None  # nothing followed yet
    _climb(loop, link, 1.0)
    pt = loop.messages.build(85, loop.clock.now())
    assert pt.coordinate_frame == 1 and pt.type_mask == 1479 and pt.vz == pytest.approx(-1.0)
