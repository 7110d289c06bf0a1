"""Property tests of every parser of outside input (hypothesis, bounded): the plant's MAVLink
handlers, the companion's MAVLink decoding and session, the spec loaders, the Zenoh config query.

Each either accepts the input or refuses it in the documented way; nothing else may escape,
and the state behind the parser stays finite."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightspec import SpecError, load_scenario, load_vehicle
from tests.conftest import CONFIG
from tests.fuzz_strategies import FOCUS, GARBAGE, load_base, mavlink, messages, mutated, packed, to_toml

FUZZ = settings(max_examples=150, deadline=2000, database=None, suppress_health_check=list(HealthCheck))


# ---------------------------------------------------------------- the plant (sitl_plant)
def _plant():
    from tests.unit.sitl_plant.test_loop import _loop

    loop, link, gcs = _loop()
    return loop, link


@FUZZ
@given(st.lists(st.binary(max_size=300), max_size=8))
def test_plant_random_bytes(chunks):
    loop, link = _plant()
    for data in chunks:
        link.inbox.extend(link._parse("peer", data))
    loop.run(until_s=loop.clock.now() + 0.1)
    assert loop.plant.is_finite()
    assert loop.faults["handler_error"] == 0


@FUZZ
@given(st.lists(messages(), min_size=1, max_size=12), st.booleans())
def test_plant_random_messages_while_flying(msgs, airborne):
    from tests.unit.sitl_plant.test_loop import _climb

    loop, link = _plant()
    if airborne:
        _climb(loop, link, until=1.0)
    for msg in msgs:
        buf = packed(msg, sysid=9, compid=191)
        if buf is not None:
            link.inbox.extend(link._parse("peer", buf))
        loop.run(until_s=loop.clock.now() + 0.05)
    assert loop.plant.is_finite()
    assert loop.faults["handler_error"] == 0
    assert np.all(np.isfinite(loop.mu))
    loop.summary()  # the exit summary is JSON-ready whatever came in
    import json

    json.dumps(loop.summary())


def test_plant_signed_link_refuses_every_unsigned_command():
    """With a key, no COMMAND_LONG / SET_MODE / setpoint without the signature reaches a handler."""
    from flightspec.signing import allow_unsigned

    loop, link = _plant()
    link.set_signing(bytes(range(32)), 0, allow_unsigned)

    @FUZZ
    @given(messages(classes=FOCUS))
    def throw(msg):
        buf = packed(msg, sysid=9, compid=191)
        if buf is None:
            return
        for m in link._parse("peer", buf):
            if m.get_type() not in ("BAD_DATA", "HEARTBEAT", "RADIO_STATUS"):
                raise AssertionError(f"unsigned {m.get_type()} accepted")
            link.inbox.append(m)
        loop.run(until_s=loop.clock.now() + 0.02)

    throw()
    assert not loop.vehicle.armed and loop.faults["bad_signature"] > 0


# ---------------------------------------------------------------- the companion (offboard.link)
class _Conn:
    """Just enough of MavlinkConnection for VehicleSession: poll() hands out parsed messages."""

    source_component = 191
    url = "fuzz"

    def __init__(self):
        self.inbox = []
        self.sent = []

    def open(self):
        return self

    def close(self):
        pass

    def tick(self, now_s):
        pass

    def send(self, msg):
        self.sent.append(msg)

    def poll(self):
        out, self.inbox = self.inbox, []
        return out


@FUZZ
@given(st.lists(st.one_of(messages(), st.binary(max_size=200)), min_size=1, max_size=15))
def test_companion_decodes_anything(items):
    from offboard.clock import FakeClock
    from offboard.link import codec
    from offboard.link.session import VehicleSession

    clock = FakeClock()
    conn = _Conn()
    session = VehicleSession(conn, clock).open()
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    # a real vehicle first, so that target-filtered paths (position, acks, texts) are exercised too
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 1, 6 << 16, 4, 3)
    conn.inbox.extend(parser.parse_buffer(packed(hb)) or [])
    for item in items:
        buf = item if isinstance(item, bytes) else packed(item, sysid=1, compid=1)
        if buf is None:
            continue
        msgs = [m for m in (parser.parse_buffer(buf) or []) if m.get_type() != "BAD_DATA"]
        for m in msgs:
            codec.decode(m, clock.now())  # the pure decoder alone
        conn.inbox.extend(msgs)
        clock.advance(0.01)
        session.update()
    state = session.vehicle_state()
    if state is not None and state.finite:
        # a state the loop would use is finite throughout; a non-finite one is flagged (and the loop
        # treats it as stale: zero velocity)
        assert np.all(np.isfinite(state.eta)) and np.all(np.isfinite(state.nu))
    assert isinstance(session.mode, str)  # any custom_mode has a printable name
    session.heartbeat_age_s(clock.now())


# ---------------------------------------------------------------- the companion's UDP transport
def _hb(custom_mode: int) -> bytes:
    return packed(mavlink.MAVLink_heartbeat_message(2, 12, 129, custom_mode, 4, 3))


@FUZZ
@given(GARBAGE)
def test_transport_garbage_between_two_good_frames_costs_only_itself(garbage):
    """Whatever lies between two good frames of one datagram (noise, false starts with any length,
    cut or corrupted real frames), both good frames come out, first and last."""
    from offboard.link.udp import DatagramParser

    msgs, _garbage = DatagramParser(mavlink.MAVLink(None)).parse(_hb(111) + garbage + _hb(222))
    beats = [m.custom_mode for m in msgs if m.get_type() == "HEARTBEAT"]
    assert beats[0] == 111 and beats[-1] == 222


@settings(max_examples=40, deadline=3000, database=None, suppress_health_check=list(HealthCheck))
@given(st.lists(GARBAGE, min_size=1, max_size=3))
def test_transport_garbage_datagrams_before_a_good_one(datagrams):
    """Over a real socket: garbage datagrams never swallow the good datagram that follows them."""
    import socket
    import time

    from offboard.link.connection import MavlinkConnection
    from offboard.ports import free_port

    port = free_port()
    with MavlinkConnection(f"udpin:127.0.0.1:{port}") as conn, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for data in datagrams:
            tx.sendto(data, ("127.0.0.1", port))
        tx.sendto(_hb(333), ("127.0.0.1", port))
        got, end = [], time.monotonic() + 1.0
        while 333 not in got and time.monotonic() < end:
            got += [m.custom_mode for m in conn.poll() if m.get_type() == "HEARTBEAT"]
            time.sleep(0.002)
        assert 333 in got


# ---------------------------------------------------------------- spec loaders (flightspec)
SCENARIOS = [p for p in sorted((CONFIG / "scenarios").glob("*.toml"))]
SCENARIO_BASES = [load_base(p) for p in SCENARIOS]
VEHICLE_BASE = load_base(CONFIG / "m100.toml")


def _check_scenario(spec):
    assert math.isfinite(spec.duration_s) and spec.duration_s > 0
    assert np.all(np.isfinite(spec.eta0)) and np.all(np.isfinite(spec.nu0))
    for t in (0.0, 1.7, spec.duration_s):
        s = spec.reference.sample(t)
        assert np.all(np.isfinite(s.eta)) and np.all(np.isfinite(s.eta_dot)) and np.all(np.isfinite(s.eta_ddot))
        assert np.all(np.isfinite(spec.disturbance.value(t)))


@FUZZ
@given(st.sampled_from(range(len(SCENARIO_BASES))).flatmap(lambda i: mutated(SCENARIO_BASES[i])))
def test_scenario_loader_mutations(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("sc") / "s.toml"
    path.write_text(to_toml(doc))
    try:
        spec = load_scenario(path)
    except SpecError as exc:
        assert str(path) in str(exc)  # names the file
        return
    _check_scenario(spec)


@FUZZ
@given(mutated(VEHICLE_BASE))
def test_vehicle_and_config_loader_mutations(tmp_path_factory, doc):
    from offboard.config import load_config

    path = tmp_path_factory.mktemp("veh") / "v.toml"
    path.write_text(to_toml(doc))
    for loader in (load_vehicle, load_config):
        try:
            spec = loader(path)
        except SpecError as exc:
            assert str(path) in str(exc)
            continue
        xi = spec.xi if hasattr(spec, "xi") else spec.vehicle.xi
        assert np.all(np.isfinite(xi))


@FUZZ
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode)))
def test_scenario_loader_random_text(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("raw") / "r.toml"
    path.write_bytes(data)
    with pytest.raises(SpecError):
        load_scenario(path)  # nothing random is a complete scenario


# ---------------------------------------------------------------- the Zenoh config query
@FUZZ
@given(st.dictionaries(st.text(max_size=10), st.text(max_size=10), max_size=4))
def test_config_query_answers_or_refuses(params):
    from offboard.telemetry.zenoh_sink import QueryError, answer_config_query

    try:
        reply = answer_config_query(params, {"a": 1}, {"b": 2})
    except QueryError:
        return
    assert "schema_version" in reply and ({"config", "status"} & set(reply))


@FUZZ
@given(st.text(max_size=80), st.binary(max_size=200))
def test_telemetry_key_and_payload_parsers(key, payload):
    from offboard.telemetry import schema

    schema.parse_key(key)
    try:
        schema.loads(payload)
    except schema.SchemaError:
        pass
