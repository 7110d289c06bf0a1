import json
import logging
import threading
import time

import pytest

from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, open_session
from offboard.telemetry.zenoh_sink import QueryError, ZenohSink, answer_config_query
from tests.conftest import wait_for
from tests.unit.telemetry.test_schema import sample
from tests.zenoh_ports import endpoint, free_tcp_port


class FakePublisher:
    def __init__(self, owner, key):
        self.owner, self.key = owner, key

    def put(self, data):
        self.owner.entered.set()
        if self.owner.closed:
            raise RuntimeError("session closed")
        self.owner.gate.wait()  # a slow network: blocks until the test opens the gate
        self.owner.puts.append((self.key, data))

    def undeclare(self):
        pass


class FakeSession:
    """Just enough of zenoh.Session for ZenohSink, with a publisher the test can stall or break."""

    def __init__(self, closed=False):
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.closed = closed
        self.puts = []
        self.queryable_cb = None

    def declare_publisher(self, key, **kw):
        return FakePublisher(self, key)

    def liveliness(self):
        return self

    def declare_token(self, key):
        return FakePublisher(self, key)

    def declare_queryable(self, key, cb):
        self.queryable_cb = cb
        return FakePublisher(self, key)

    def close(self):
        self.gate.set()


def test_publish_drops_oldest_when_the_publisher_is_stalled():
    fake = FakeSession()
    sink = ZenohSink("v1", session_factory=lambda: fake, queue_size=8).open()
    sink.publish(sample(seq=0))
    assert fake.entered.wait(2.0)  # the thread holds sample 0 inside a stalled put
    for seq in range(1, 100):
        sink.publish(sample(seq=seq))  # must all return although the network is stuck
    assert sink.queued == 100
    assert sink.dropped_queue_full == 99 - 8
    assert [s.seq for s in sink._queue.items()] == list(range(92, 100))  # newest kept
    assert sink.counters()["queue_depth"] == 8
    fake.gate.set()
    assert wait_for(lambda: sink.published == 9, 5.0)
    sink.close()
    assert sink.published + sink.dropped_queue_full + sink.publish_failed == sink.queued
    assert "91 dropped" in sink.summary()


def test_closed_session_counts_failures_and_warns_once(caplog):
    fake = FakeSession(closed=True)
    with caplog.at_level(logging.WARNING, logger="offboard.telemetry.zenoh_sink"):
        sink = ZenohSink("v1", session_factory=lambda: fake).open()
        for seq in range(20):
            sink.publish(sample(seq=seq))
        assert wait_for(lambda: sink.publish_failed == 20, 5.0)
        sink.close()
    assert sink.published == 0
    assert len([r for r in caplog.records if "publish failed" in r.message]) == 1


def test_unavailable_zenoh_keeps_accepting_and_counts(caplog):
    def broken():
        raise ZenohSetupError("zenoh session: Address already in use")

    with caplog.at_level(logging.WARNING, logger="offboard.telemetry.zenoh_sink"):
        sink = ZenohSink("v1", session_factory=broken).open()
        for seq in range(10):
            sink.publish(sample(seq=seq))
        assert wait_for(lambda: sink.publish_failed == 10, 5.0)
        sink.close()
    assert "Address already in use" in sink.unavailable
    assert sink.counters()["available"] is False
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1


def test_bad_endpoint_is_reported_as_setup_error():
    with pytest.raises(ZenohSetupError, match="PROTOCOL/ADDRESS:PORT"):
        open_session(ZenohOptions(connect=("127.0.0.1:7447",)))
    with pytest.raises(ZenohSetupError, match="port"):
        open_session(ZenohOptions(listen=("tcp/127.0.0.1:99999",)))


def test_port_in_use_makes_sink_unavailable_not_fatal():
    port = free_tcp_port()
    holder = open_session(ZenohOptions(listen=(endpoint(port),)))
    try:
        sink = ZenohSink("v1", ZenohOptions(listen=(endpoint(port),))).open()
        sink.publish(sample())
        assert wait_for(lambda: sink.publish_failed == 1, 5.0)
        sink.close()
        assert sink.unavailable and "in use" in sink.unavailable.lower()
    finally:
        holder.close()


def test_config_query_answers_and_rejects_bad_input():
    running = {"controller": "mod", "rate_hz": 30.0}
    status = {"publisher": {"dropped_queue_full": 0}}
    assert answer_config_query({}, running, status) == {"schema_version": 1, "config": running, "status": status}
    assert "status" not in answer_config_query({"what": "config"}, running, status)
    assert "config" not in answer_config_query({"what": "status"}, running, status)
    with pytest.raises(QueryError, match="what="):
        answer_config_query({"what": "everything"}, running, status)
    with pytest.raises(QueryError, match="unknown query parameter"):
        answer_config_query({"bogus": "1"}, running, status)


class FakeQuery:
    def __init__(self, parameters):
        self.parameters = parameters
        self.replies, self.errors = [], []

    def reply(self, key, payload, encoding=None):
        self.replies.append((key, json.loads(payload)))

    def reply_err(self, payload, encoding=None):
        self.errors.append(json.loads(payload))


def test_query_callback_replies_on_the_concrete_key_and_errs_on_bad_input():
    fake = FakeSession()
    fake.gate.set()
    sink = ZenohSink("v4", session_factory=lambda: fake, running_config={"controller": "nominal"}).open()
    ok = FakeQuery({"what": "all"})
    fake.queryable_cb(ok)
    assert ok.replies[0][0] == "offboard/v4/config"
    assert ok.replies[0][1]["config"] == {"controller": "nominal"}
    bad = FakeQuery({"what": 42})
    fake.queryable_cb(bad)
    assert bad.replies == [] and "what=" in bad.errors[0]["error"]
    sink.close()


def test_real_session_topics_encoding_liveliness_and_query():
    """Over a real zenoh session on a free loopback port: what a subscriber sees."""
    port = free_tcp_port()
    sink = ZenohSink("v5", ZenohOptions(listen=(endpoint(port),)), running_config={"k": 1}).open()
    client = open_session(ZenohOptions(connect=(endpoint(port),)))
    got, alive = {}, []
    sub = client.declare_subscriber(
        "offboard/v5/**", lambda s: got.setdefault(str(s.key_expr), (str(s.encoding), json.loads(s.payload.to_bytes())))
    )
    lsub = client.liveliness().declare_subscriber("offboard/*/alive", lambda s: alive.append(str(s.kind)), history=True)
    try:
        assert wait_for(lambda: alive, 5.0)
        assert wait_for(lambda: client.info.peers_zid(), 5.0)
        time.sleep(0.3)  # let the subscription declaration reach the sink's session
        for seq in range(3):
            sink.publish(sample(vehicle_id="v5", seq=seq))
        assert wait_for(lambda: len(got) == 7, 5.0), got.keys()
        enc, payload = got["offboard/v5/estimate/observer"]
        assert enc == "application/json;offboard.telemetry.estimate.observer/1"
        wire = {k.split("/", 2)[2]: v[1] for k, v in got.items()}
        assert schema.decode_step(wire).vehicle_id == "v5"
        replies = list(client.get("offboard/*/config?what=config", timeout=3.0))
        assert len(replies) == 1 and json.loads(replies[0].ok.payload.to_bytes())["config"] == {"k": 1}
        errs = list(client.get("offboard/v5/config?what=nope", timeout=3.0))
        assert errs[0].err is not None and "nope" in errs[0].err.payload.to_string()
    finally:
        sink.close()
        gone = wait_for(lambda: "SampleKind.DELETE" in alive, 5.0)  # token vanishes with the controller
        sub.undeclare(), lsub.undeclare()
        client.close()
    assert gone
