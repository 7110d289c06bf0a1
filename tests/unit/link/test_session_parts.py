"""The session's parts: the names offboard.link.session offers, attributes read and written through
to the part that keeps them, the link modules' layering, and the parts alone."""

import ast
from pathlib import Path

from offboard.clock import FakeClock
from offboard.link import session as session_module
from offboard.link.codec import TimeSync
from offboard.link.session import VehicleSession
from offboard.link.streams import Arrivals
from offboard.link.timesync import RoundTrip
from tests.fakes import FakeLink, FakeVehicle

LINK = Path(session_module.__file__).parent


def test_session_offers_the_names_callers_import():
    for name in (
        "ARDUPILOT_COPTER_MODES",
        "PX4_MODES",
        "Autopilot",
        "LinkConflict",
        "LinkSetupError",
        "RequestState",
        "StreamError",
        "VehicleNotFound",
        "VehicleSession",
        "px4_custom_mode",
    ):
        assert hasattr(session_module, name), name


def test_attributes_go_through_to_the_parts():
    clock = FakeClock()
    session = VehicleSession(FakeLink(FakeVehicle(clock, "px4")), clock, command_tries=2, timesync_period_s=0.5)
    assert session.command_tries == session.commands.tries == 2
    assert session.timesync_period_s == session.round_trip.period_s == 0.5
    session.command_timeout_s = 0.25
    assert session.commands.timeout_s == 0.25
    assert session.rtt_samples_s is session.round_trip.samples_s
    session.open().wait_for_vehicle(5.0)
    assert session.heartbeat is session.vehicle.heartbeat is not None
    assert session.target_system == session.peers.target_system is not None


def test_parts_do_not_import_the_session_or_what_uses_it():
    for path in LINK.glob("*.py"):
        tree = ast.parse(path.read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        above = {m for m in imported if m.startswith(("offboard.loop", "offboard.flight", "offboard.commands"))}
        assert not above, f"{path.name} imports {above}"
        if path.name not in ("session.py", "setup.py"):
            assert "offboard.link.session" not in imported, path.name


def test_arrival_rate_counts_the_window():
    arrivals = Arrivals()
    for k in range(100):
        arrivals.record(32, k * 0.02)  # 50 Hz for 2 s
    assert arrivals.rate_hz(32, 1.98, window_s=1.0) == 50.0
    assert arrivals.rate_hz(32, 10.0) == 0.0 and arrivals.rate_hz(30, 1.0) == 0.0


class _Sent:
    def __init__(self):
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)


def test_round_trip_pairs_answers_with_requests():
    conn = _Sent()
    rt = RoundTrip(conn, period_s=1.0)
    rt.tick(10.0)
    rt.tick(10.5)  # not yet due
    assert len(conn.sent) == 1
    ts1 = conn.sent[0].ts1
    rt.on_timesync(TimeSync(t_s=10.03, sysid=1, tc1_ns=0, ts1_ns=ts1))  # the vehicle's own request
    assert rt.samples_s == []
    rt.on_timesync(TimeSync(t_s=10.03, sysid=1, tc1_ns=5, ts1_ns=ts1))
    rt.on_timesync(TimeSync(t_s=10.04, sysid=1, tc1_ns=5, ts1_ns=ts1))  # answered already
    assert len(rt.samples_s) == 1 and abs(rt.samples_s[0] - 0.03) < 1e-9
    RoundTrip(conn, period_s=0.0).tick(0.0)  # period 0: never sends
    assert len(conn.sent) == 1
