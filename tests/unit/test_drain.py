"""flightspec.drain.DrainQueue: never waits, drops the oldest when full, finishes what is queued on close."""

import threading

import pytest

from flightspec.drain import DrainQueue


def test_a_stalled_consumer_never_holds_the_producer_and_the_newest_are_kept():
    entered, release, handled = threading.Event(), threading.Event(), []
    q = DrainQueue(lambda item: (entered.set(), release.wait(5), handled.append(item)), maxlen=4, name="test-drain")
    q.start()
    q.put(0)
    assert entered.wait(5)  # the thread holds item 0 in a handler that stalls; the rest pile up
    for k in range(1, 20):
        q.put(k)
    assert len(q) == 4 and q.dropped == 20 - 1 - 4 and q.items() == [16, 17, 18, 19]
    release.set()
    q.close()
    assert handled == [0, 16, 17, 18, 19]  # what was queued at close is still handled


def test_a_queue_needs_room():
    with pytest.raises(ValueError, match="queue_size"):
        DrainQueue(print, maxlen=0, name="x")
