"""How a flight ended: the stop reason (the process exit status) and the flight's result."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from offboard.experiment.trace import Trace


class StopReason(enum.Enum):
    """Why a flight ended; the value is the process exit status."""

    COMPLETED = 0
    LINK_LOST = 3
    PILOT_TAKEOVER = 4
    REFUSED = 5  # the vehicle refused or never confirmed a step of the sequence
    NOT_ENGAGED = 6  # the companion refused to start (arming/takeover not allowed, start checks): untouched
    SAFETY_STOP = 7  # geofence or stale-telemetry limit: stopped and handed back in a hold
    INTERNAL_ERROR = 8  # an exception in the loop: logged, the vehicle told to hold
    NAVIGATION_LOST = 9  # the autopilot's position is no longer valid or accurate enough: hold asked, stopped
    INTERRUPTED = 130

    @property
    def exit_code(self) -> int:
        return self.value


@dataclass
class FlightResult:
    reason: StopReason
    message: str
    trace: Trace
    timing: dict = field(default_factory=dict)
    events: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return self.reason.exit_code
