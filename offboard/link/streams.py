"""Telemetry streams: asking the vehicle for them and checking that each arrives at its rate.

Each stream is first asked for with SET_MESSAGE_INTERVAL; when that is refused, unanswered, or
the stream still does not come at half the rate, REQUEST_DATA_STREAM is sent for the message's
stream group (ArduPilot's legacy rates, which default to 0 on a new link). A stream's rate is
measured over a window once its request settled, and over a whole window from its first
message. REQUEST_DATA_STREAM has no ACK, so it is repeated while nothing comes.

ArduPilot accepts LOCAL_POSITION_NED at once but sends it only when its EKF has an origin (tens
of seconds after boot), so a missing stream is waited for, with progress logged.

`Arrivals` keeps the receive times the rates are measured from; `StreamSetup` is the blocking
set-up run by `VehicleSession.start_streams`, handed the session's calls it needs.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.commands import CommandRequest, RequestState
from offboard.link.errors import StreamError
from offboard.link.vehicle import VehicleView

_ARRIVALS_KEPT = 512  # receive times kept per message id
_SETTLE_S = 0.2  # after a request settled, before its stream's rate counts
_FALLBACK_REPEAT_S = 1.0  # REQUEST_DATA_STREAM is repeated this often while the stream is silent


class Arrivals:
    """Receive times of the vehicle's messages, per message id."""

    def __init__(self):
        self._times: dict[int, deque] = {}

    def record(self, msg_id: int, t: float) -> None:
        self._times.setdefault(msg_id, deque(maxlen=_ARRIVALS_KEPT)).append(t)

    def rate_hz(self, msg_id: int, now: float, window_s: float = 1.0) -> float:
        """Messages of `msg_id` per second over the last `window_s`."""
        times = self._times.get(msg_id, ())
        return sum(1 for t in times if now - window_s < t <= now) / window_s


@dataclass
class StreamCheck:
    """One stream asked for by start_streams(): how, and what arrived."""

    msg_id: int
    requested_hz: float
    how: str = ""
    request: CommandRequest | None = None
    interval_result: str = ""  # why SET_MESSAGE_INTERVAL was not enough, if it was not
    settled_at: float | None = None
    fallback_sent_at: float | None = None
    first_seen_at: float | None = None
    measured_hz: float = 0.0
    done: bool = False
    ok: bool = False

    @property
    def name(self) -> str:
        return codec.message_name(self.msg_id)

    def describe(self) -> str:
        tried = "SET_MESSAGE_INTERVAL" + (f" ({self.interval_result})" if self.interval_result else "")
        if self.fallback_sent_at is not None:
            tried += ", then REQUEST_DATA_STREAM"
        return f"{self.name} at {self.measured_hz:.1f} Hz of {self.requested_hz:g} Hz requested (tried {tried})"


class StreamSetup:
    """Asks for streams and waits until each arrives, fails or the time is up.

    step():                             one session update (drains the link, retries commands)
    request_interval(msg_id, rate_hz):  SET_MESSAGE_INTERVAL, tracked -> CommandRequest
    request_data_stream(group, rate_hz): REQUEST_DATA_STREAM (no ACK)
    """

    def __init__(
        self,
        clock,
        arrivals: Arrivals,
        vehicle: VehicleView,
        *,
        step: Callable[[], None],
        request_interval: Callable[[int, float], CommandRequest],
        request_data_stream: Callable[[int, float], None],
        log: Callable[[str], None],
        url: str,
    ):
        self.clock = clock
        self.arrivals = arrivals
        self.vehicle = vehicle
        self.step = step
        self.request_interval = request_interval
        self.request_data_stream = request_data_stream
        self.log = log
        self.url = url

    def run(
        self, rates_hz: dict[int, float], timeout_s: float, window_s: float, poll_s: float, progress_s: float
    ) -> dict[int, StreamCheck]:
        """-> a check per message id; raises StreamError naming every stream that did not arrive within
        `timeout_s`. A stream that arrives slower than half its rate is returned with ok=False."""
        checks = {msg_id: StreamCheck(msg_id, hz) for msg_id, hz in rates_hz.items()}
        start = self.clock.now()
        for c in checks.values():
            c.request = self.request_interval(c.msg_id, c.requested_hz)
            c.how = "SET_MESSAGE_INTERVAL"
        next_progress = start + progress_s
        while True:
            self.step()
            now = self.clock.now()
            for c in checks.values():
                if not c.done:
                    self._step_check(c, now, window_s)
            if all(c.done for c in checks.values()):
                return checks
            if now >= next_progress:
                next_progress = now + progress_s
                self.log(
                    f"waiting {now - start:.0f} s of {timeout_s:g} s for telemetry: "
                    + "; ".join(c.describe() for c in checks.values() if not c.done)
                    + (
                        " (ArduPilot sends LOCAL_POSITION_NED once its EKF has an origin)"
                        if self.vehicle.autopilot is Autopilot.ARDUPILOT
                        else ""
                    )
                )
            if now - start > timeout_s:
                missing = [c for c in checks.values() if not c.done]
                if all(c.measured_hz > 0 for c in missing):  # arriving, only slower than asked
                    for c in missing:
                        c.done, c.ok = True, False
                    return checks
                raise StreamError(
                    "telemetry did not arrive: "
                    + "; ".join(c.describe() for c in missing if c.measured_hz == 0)
                    + f" (within {timeout_s:g} s on {self.url})"
                )
            self.clock.sleep_until(self.clock.now() + poll_s)

    def _step_check(self, c: StreamCheck, now: float, window_s: float) -> None:
        if c.settled_at is None:
            if c.request.state is RequestState.DONE:
                c.settled_at = now
            elif c.request.state is RequestState.FAILED:
                c.interval_result = c.request.detail
                self._fall_back(c, now)
            return
        c.measured_hz = self.arrivals.rate_hz(c.msg_id, now, window_s)
        if c.measured_hz > 0 and c.first_seen_at is None:
            c.first_seen_at = now
        if now - c.settled_at < _SETTLE_S + window_s:
            return
        if c.first_seen_at is not None and now - c.first_seen_at < window_s:
            return  # a stream that just began: measure it over a whole window
        if c.measured_hz >= 0.5 * c.requested_hz:
            c.done, c.ok = True, True
        elif c.fallback_sent_at is None:
            c.interval_result = (
                c.interval_result or f"{codec.result_name(c.request.result or 0)} but {c.measured_hz:.1f} Hz"
            )
            self._fall_back(c, now)
        elif now - c.fallback_sent_at >= _FALLBACK_REPEAT_S and c.measured_hz == 0:
            self._fall_back(c, now)  # REQUEST_DATA_STREAM has no ACK: repeat it while nothing comes

    def _fall_back(self, c: StreamCheck, now: float) -> None:
        group = codec.DATA_STREAM_OF_MESSAGE.get(c.msg_id)
        if group is None:
            c.settled_at = now
            return
        self.request_data_stream(group, c.requested_hz)
        c.fallback_sent_at = now
        c.settled_at = now
        c.how = "REQUEST_DATA_STREAM"
