"""Round trip to the vehicle, measured with TIMESYNC.

A request carries a unique ts1 (our clock, ns); the vehicle's answer echoes it with tc1 set,
so the round trip is the answer's receive time minus the request's send time. The session sends
one every `period_s` during flight (`tick`); `measure` asks for several before the loop starts.
Requests never answered are forgotten, oldest first.

The answer's tc1 is the vehicle's own clock (PX4, ArduPilot and sitl-plant: time since boot, the
base of their time_boot_ms), true about half the round trip before it arrived. So each answer also
gives the offset from our clock to the vehicle's boot clock; `boot_offset_s` is the one of the
answer with the shortest round trip among the newest few (a late answer, such as one buffered
while we were stalled, is the least exact). It maps the autopilot's time_boot_ms stamps onto our
clock (`to_local_s`): a state buffered while we did not run is then as old as it is, not as fresh
as its arrival. None while no answer has come (some links never answer TIMESYNC).
"""

from __future__ import annotations

import statistics
from collections.abc import Callable

from offboard.link import codec
from offboard.link.codec import TimeSync

_UNANSWERED_KEPT = 32  # requests remembered while unanswered
_OFFSETS_KEPT = 8  # newest answers the boot-clock offset is chosen from


class RoundTrip:
    """TIMESYNC requests sent on `connection` and the round trips (seconds) their answers show."""

    def __init__(self, connection, period_s: float = 1.0):
        self.connection = connection
        self.period_s = period_s
        self.samples_s: list[float] = []
        self._sent: dict[int, float] = {}  # ts1 (ns) -> clock time sent
        self._next_s: float | None = None
        self._offsets: list[tuple[float, float]] = []  # (round trip s, vehicle boot clock - our clock s)

    @property
    def boot_offset_s(self) -> float | None:
        """The vehicle's boot clock minus ours (seconds), None before the first answer."""
        return min(self._offsets)[1] if self._offsets else None

    def to_local_s(self, time_boot_ms: int) -> float | None:
        """A time_boot_ms stamp of the vehicle on our clock; None without an answer yet."""
        off = self.boot_offset_s
        return None if off is None else time_boot_ms / 1e3 - off

    def tick(self, now: float) -> None:
        """Send a request when one is due (never with period_s <= 0)."""
        if self.period_s > 0:
            if self._next_s is None or now >= self._next_s:
                self.send(now)
                self._next_s = now + self.period_s

    def send(self, now: float) -> None:
        ts1 = int(now * 1e9) + len(self._sent)  # unique per request
        self._sent[ts1] = now
        if len(self._sent) > _UNANSWERED_KEPT:  # unanswered ones: forget the oldest
            self._sent.pop(next(iter(self._sent)))
        self.connection.send(codec.build_timesync(ts1))

    def on_timesync(self, ts: TimeSync) -> None:
        if ts.tc1_ns == 0:
            return  # the vehicle's own request, not an answer to ours
        sent = self._sent.pop(ts.ts1_ns, None)
        if sent is not None:
            rtt = ts.t_s - sent
            self.samples_s.append(rtt)
            self._offsets.append((rtt, ts.tc1_ns / 1e9 - (sent + rtt / 2)))
            del self._offsets[:-_OFFSETS_KEPT]

    def measure(
        self, clock, step: Callable[[], None], samples: int, timeout_s: float, spacing_s: float, poll_s: float
    ) -> float | None:
        """Block until `samples` more answers (or the timeout), calling `step()` to receive them:
        -> their median round trip, None if none was answered."""
        start = clock.now()
        have = len(self.samples_s)
        next_send = start
        while len(self.samples_s) - have < samples and clock.now() - start < timeout_s:
            now = clock.now()
            if now >= next_send:
                self.send(now)
                next_send = now + spacing_s
            step()
            clock.sleep_until(clock.now() + poll_s)
        got = self.samples_s[have:]
        return statistics.median(got) if got else None
