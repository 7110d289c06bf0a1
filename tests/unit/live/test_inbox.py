"""LiveInbox with a fake Zenoh session: callbacks only enqueue (bounded, overflow counted),
poll() parses and acknowledges what does not parse, acks and state are published as JSON."""

from __future__ import annotations

import json
import threading
from types import SimpleNamespace

import numpy as np

from offboard.live.commands import Ack, Goal, Hold, LiveState, Refusal, ack_from_json
from offboard.live.inbox import LiveInbox

VID = "px4-1"


class FakePublisher:
    def __init__(self):
        self.puts: list[bytes] = []

    def put(self, payload):
        self.puts.append(bytes(payload))

    def undeclare(self):
        pass


class FakeSession:
    def __init__(self):
        self.subscribers: dict[str, object] = {}
        self.publishers: dict[str, FakePublisher] = {}
        self.closed = False

    def declare_subscriber(self, key, cb):
        self.subscribers[key] = cb
        return SimpleNamespace(undeclare=lambda: None)

    def declare_publisher(self, key, **_kw):
        return self.publishers.setdefault(key, FakePublisher())

    def close(self):
        self.closed = True

    def put(self, key, payload: bytes):
        """Deliver as zenoh would: to the subscriber whose `cmd/*` matches."""
        head, _, _ = key.rpartition("/")
        self.subscribers[head + "/*"](SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload)))


def _open(**kw):
    s = FakeSession()
    inbox = LiveInbox(VID, session_factory=lambda: s, **kw).open()
    return s, inbox


def test_constructor_does_no_io():
    calls = []
    LiveInbox(VID, session_factory=lambda: calls.append(1))
    assert calls == []


def test_keys_and_goal_through_poll():
    s, inbox = _open()
    assert list(s.subscribers) == ["offboard/px4-1/cmd/*"]
    assert set(s.publishers) == {"offboard/px4-1/live/ack", "offboard/px4-1/live/state"}
    body = {"vehicle_id": VID, "seq": 7, "north_m": 1, "east_m": 2, "down_m": -3}
    s.put("offboard/px4-1/cmd/goal", json.dumps(body).encode())
    assert inbox.poll() == [Goal(VID, 7, 1.0, 2.0, -3.0)]
    assert inbox.poll() == []
    assert s.publishers["offboard/px4-1/live/ack"].puts == []  # the loop acknowledges commands


def test_refused_payload_is_acked_and_counted():
    s, inbox = _open()
    s.put("offboard/px4-1/cmd/goal", b'{"vehicle_id": "px4-1", "seq": 9, "north_m": NaN}')
    s.put("offboard/px4-1/cmd/land", b'{"vehicle_id": "px4-2", "seq": 10}')
    s.put("offboard/px4-1/cmd/dance", b"{}")
    got = inbox.poll()
    assert [r.kind for r in got] == ["non_finite", "wrong_vehicle", "malformed"]
    acks = [ack_from_json(p) for p in s.publishers["offboard/px4-1/live/ack"].puts]
    assert [(a.seq, a.kind, a.accepted) for a in acks] == [
        (9, "goal", False),
        (10, "land", False),
        (-1, "dance", False),
    ]
    assert acks[0].refusal.kind == "non_finite"
    summ = inbox.summary()
    assert summ["refused"] == {"goal": {"non_finite": 1}, "land": {"wrong_vehicle": 1}, "dance": {"malformed": 1}}
    assert summ["refused_total"] == 3 and summ["received"] == 3


def test_ack_and_state_published_and_counted():
    s, inbox = _open()
    inbox.ack(Ack(VID, 1, True, "goal"))
    inbox.ack(Ack(VID, 2, False, "goal", Refusal("geofence", "outside")))
    inbox.publish_state(LiveState.MOVING, seq=1, target_ned_m=np.array([1.0, 2.0, -3.0]), distance_m=float("nan"))
    state = json.loads(s.publishers["offboard/px4-1/live/state"].puts[-1])
    assert state["state"] == "moving" and state["seq"] == 1
    assert state["target_ned_m"] == [1.0, 2.0, -3.0] and state["distance_m"] is None
    assert state["accepted"]["goal"] == 1 and state["refused"] == {"goal": {"geofence": 1}}
    assert inbox.summary()["accepted"] == {"goal": 1, "trajectory": 0, "hold": 0, "land": 0}


def test_overflow_drops_new_and_counts():
    s, inbox = _open(queue_size=4)
    for i in range(10):
        s.put("offboard/px4-1/cmd/hold", json.dumps({"vehicle_id": VID, "seq": i}).encode())
    got = inbox.poll()
    assert got == [Hold(VID, i) for i in range(4)]
    assert inbox.summary()["overflow"] == 6


def test_push_from_another_front_end_and_threads():
    s, inbox = _open(queue_size=10_000)
    inbox.push(Refusal("malformed", "bad PoseStamped"))

    def flood(k):
        for i in range(500):
            inbox.push(Hold(VID, k * 1000 + i))

    threads = [threading.Thread(target=flood, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    got = inbox.poll()
    assert len(got) == 2001 and got[0] == Refusal("malformed", "bad PoseStamped")
    assert inbox.summary()["pushed"] == 2001 and inbox.summary()["refused"] == {"pushed": {"malformed": 1}}


def test_shared_session_is_not_closed():
    s = FakeSession()
    inbox = LiveInbox(VID, session=s).open()
    inbox.close()
    assert not s.closed
    s2, inbox2 = _open()
    inbox2.close()
    assert s2.closed
    inbox2.ack(Ack(VID, 1, True, "hold"))  # closed: counted, not published, no crash
