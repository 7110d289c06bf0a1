"""Commands and mode changes in flight: COMMAND_LONG retried until ACKed, mode requests settled
by what the vehicle shows.

A command is resent every `timeout_s` (with its confirmation count) until a COMMAND_ACK answers
it or `tries` are spent; an IN_PROGRESS ACK keeps it waiting without resending. A newer request
of the same command supersedes a pending one (per message id for the interval and request
commands). A mode request is DONE only when a HEARTBEAT or CURRENT_MODE received after it shows
the mode: an ACK alone is not enough, as PX4 ACKs a mode it then does not enter, and ACKs twice.

`CommandTracker` keeps the requests; the session hands it the ACKs that count and tells it when
the shown mode may have changed. It sends through the callable it is given.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from offboard.link import codec
from offboard.link.codec import CommandAck
from offboard.link.vehicle import VehicleView

# commands that stand apart per message id (param1): one for LOCAL_POSITION_NED does not replace one for ATTITUDE
PER_MESSAGE_COMMANDS = frozenset({codec.MAV_CMD_SET_MESSAGE_INTERVAL, codec.MAV_CMD_REQUEST_MESSAGE})

# how long a settled request stays listed (seconds), for callers that look at it after the fact
_KEEP_SETTLED_S = 5.0


class RequestState(enum.Enum):
    PENDING = "pending"
    DONE = "done"
    FAILED = "failed"


@dataclass
class CommandRequest:
    """One COMMAND_LONG in flight: retried until ACKed or out of tries."""

    command: int
    params: tuple
    label: str
    first_sent_s: float
    last_sent_s: float
    tries: int = 1
    state: RequestState = RequestState.PENDING
    result: int | None = None
    detail: str = ""

    @property
    def pending(self) -> bool:
        return self.state is RequestState.PENDING


@dataclass
class ModeRequest:
    """A mode change: DONE only when a HEARTBEAT received after the request shows the mode."""

    name: str
    command: CommandRequest
    deadline_s: float
    state: RequestState = RequestState.PENDING
    detail: str = ""

    @property
    def pending(self) -> bool:
        return self.state is RequestState.PENDING


class CommandTracker:
    """The commands and mode requests in flight; `send(request, confirmation)` puts one on the link."""

    def __init__(
        self,
        vehicle: VehicleView,
        send: Callable[[CommandRequest, int], None],
        *,
        timeout_s: float = 0.5,
        tries: int = 3,
        mode_confirm_s: float = 3.0,
    ):
        self.vehicle = vehicle
        self.send = send
        self.timeout_s = timeout_s
        self.tries = tries
        self.mode_confirm_s = mode_confirm_s
        self.commands: list[CommandRequest] = []
        self.modes: list[ModeRequest] = []

    def command(self, command: int, params, label: str | None, now: float) -> CommandRequest:
        """Send a COMMAND_LONG now (first try) and track it; a pending one of the same command is superseded."""
        params = tuple(params)
        for old in self.commands:
            if (
                old.pending
                and old.command == command
                and (command not in PER_MESSAGE_COMMANDS or old.params[:1] == params[:1])
            ):
                old.state, old.detail = RequestState.FAILED, "superseded"
        req = CommandRequest(command, tuple(params), label or codec.command_name(command), now, now)
        self.commands.append(req)
        self.send(req, 0)
        return req

    def set_mode(self, name: str, params: tuple[float, float, float], now: float) -> ModeRequest:
        """DO_SET_MODE with `params`; the request waits for the mode to be shown until its deadline."""
        cmd = self.command(codec.MAV_CMD_DO_SET_MODE, params, f"set mode {name}", now)
        req = ModeRequest(name, cmd, cmd.first_sent_s + self.timeout_s * self.tries + self.mode_confirm_s)
        self.modes.append(req)
        return req

    def on_ack(self, ack: CommandAck) -> None:
        """An ACK from the vehicle, addressed to us: it settles the oldest pending request of its command."""
        for req in self.commands:
            if req.pending and req.command == ack.command:
                req.result = ack.result
                if ack.result == codec.MAV_RESULT_IN_PROGRESS:
                    req.last_sent_s = ack.t_s  # keep waiting, do not resend
                    continue
                accepted = ack.result == codec.MAV_RESULT_ACCEPTED
                req.state = RequestState.DONE if accepted else RequestState.FAILED
                req.detail = codec.result_name(ack.result)
                break

    def settle_modes(self, t: float) -> None:
        """The vehicle's mode may have changed (a message received at `t`): settle the requests it shows."""
        for req in self.modes:
            if req.pending and t > req.command.first_sent_s and self.vehicle.mode == req.name:
                req.state = RequestState.DONE
                req.detail = f"{self.vehicle.mode_source} shows {req.name}"

    def service(self, now: float) -> None:
        """Resend what is unanswered, fail what is out of tries or time, forget what settled long ago."""
        for req in self.commands:
            if not req.pending or now - req.last_sent_s < self.timeout_s:
                continue
            if req.tries >= self.tries:
                req.state = RequestState.FAILED
                req.detail = f"no COMMAND_ACK after {req.tries} tries"
                continue
            self.send(req, req.tries)
            req.tries += 1
            req.last_sent_s = now
        for req in self.modes:
            if not req.pending:
                continue
            if req.command.state is RequestState.FAILED:
                req.state = RequestState.FAILED
                req.detail = f"{req.name} refused: {req.command.detail}"
            elif now > req.deadline_s:
                shown = self.vehicle.mode if self.vehicle.heartbeat else "no heartbeat"
                req.state = RequestState.FAILED
                req.detail = f"{req.name} not shown by the heartbeat within {self.mode_confirm_s:g} s (still {shown})"
        self.commands = [r for r in self.commands if r.pending or now - r.last_sent_s < _KEEP_SETTLED_S]
        self.modes = [r for r in self.modes if r.pending or now < r.deadline_s + _KEEP_SETTLED_S]
