"""Handing the vehicle back at the end of a flight, on a stop and after an error.

    HandBack(session, clock, land=False, settle_s=0.5, land_timeout_s=60.0, log=print)
      .request()      ask for the mode (or count it as shown when the vehicle is already in it)
      .retry_at(t)    the request could not be sent: ask again at clock time t
      .step(now)      -> None while under way, else an Outcome

Where a vehicle holds without a pilot: PX4 AUTO.LOITER; ArduPilot GUIDED at zero velocity (its
LOITER reads the missing RC throttle as "descend"), both Autopilot.hold_mode. With land=True,
AUTO.LAND / LAND, and the hand-back ends only when the heartbeat shows the vehicle disarmed.
The mode counts only when a HEARTBEAT shows it (the session's ModeRequest), never from the ACK.
"""

from __future__ import annotations

from dataclasses import dataclass

from offboard.link.session import RequestState


@dataclass(frozen=True)
class Outcome:
    ok: bool
    detail: str = ""


class HandBack:
    def __init__(
        self, session, clock, land: bool = False, settle_s: float = 0.5, land_timeout_s: float = 60.0, log=None
    ):
        self.session = session
        self.clock = clock
        self.land = land
        self.settle_s = settle_s
        self.land_timeout_s = land_timeout_s
        self._log = log or (lambda text: None)
        self._request = None
        self._retry_at = None
        self.shown_at: float | None = None  # when the heartbeat first showed the mode
        self._next_progress_s = 0.0

    @property
    def mode(self) -> str:
        ap = self.session.autopilot
        return ap.land_mode if self.land else ap.hold_mode

    @property
    def shown(self) -> bool:
        return self.shown_at is not None

    def request(self) -> None:
        mode = self.mode
        self.shown_at = None
        self._retry_at = None
        if self.session.mode == mode:
            self._request = None
            self.shown_at = self.clock.now()
            self._log(f"holding in {mode}" + ("" if self.land else " at zero velocity"))
            return
        self._request = self.session.set_mode(mode)
        self._log(f"requesting {mode}")

    def retry_at(self, t_s: float) -> None:
        self._request = None
        self._retry_at = t_s

    def step(self, now: float) -> Outcome | None:
        if self.shown_at is None:
            req = self._request
            if req is None:
                if self._retry_at is not None and now >= self._retry_at:
                    self.request()
                return None
            if req.state is RequestState.DONE:
                self.shown_at = now
                self._log(
                    f"vehicle in {self.session.mode}" + ("; waiting for the landing" if self.land else "; handing back")
                )
            elif req.state is RequestState.FAILED:
                self._log(f"warning: {req.detail}; vehicle left in {self.session.mode}")
                return Outcome(False, f"hold refused ({req.detail})")
            return None
        if not self.land:
            return Outcome(True) if now - self.shown_at >= self.settle_s else None
        if not self.session.armed:
            self._log("landed and disarmed")
            return Outcome(True)
        if now - self.shown_at > self.land_timeout_s:
            self._log(f"warning: still armed {self.land_timeout_s:g} s after {self.session.mode}")
            return Outcome(False, f"not disarmed within {self.land_timeout_s:g} s of landing")
        if now >= self._next_progress_s:
            self._next_progress_s = now + 2.0
            self._log(f"landing: {self.session.mode}, armed")
        return None
