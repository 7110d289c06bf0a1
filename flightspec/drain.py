"""DrainQueue: hand items to one background thread without ever waiting on it.

    producer --put(item)--> bounded deque (drops the oldest when full, counted) --> one thread --> handle(item)

Both programs publish telemetry this way (offboard's ThreadedSink, sitl_plant's TruthPublisher):
the control loop and the physics loop must never wait on a network. `put()` only appends under a
lock the thread holds for a pop; `close()` lets the thread finish what is queued, then joins it.
`handle` runs on the thread and must not raise (the callers count their own failures).
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from typing import Any


class DrainQueue:
    def __init__(self, handle: Callable[[Any], None], maxlen: int, name: str):
        if maxlen < 1:
            raise ValueError("queue_size must be >= 1")
        self._handle = handle
        self.maxlen = maxlen
        self._name = name
        self._items: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self.dropped = 0  # oldest items pushed out by a full queue

    def __len__(self) -> int:
        return len(self._items)

    def items(self) -> list:
        """What is queued, oldest first (a copy)."""
        with self._cond:
            return list(self._items)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def put(self, item) -> None:
        """O(1); never waits for the thread."""
        with self._cond:
            if len(self._items) >= self.maxlen:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def close(self, timeout_s: float = 2.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._stop:
                    self._cond.wait(timeout=0.5)
                if not self._items:
                    return
                item = self._items.popleft()
            self._handle(item)
