"""What a planner, an operator or a script may ask of a flying vehicle, and the answers.

Every command names the vehicle it is for (`vehicle_id`) and carries a sender-chosen `seq`
that the acknowledgement repeats. Frames: north/east/down in metres, the autopilot's local NED
(as LOCAL_POSITION_NED); yaw in radians, NED (clockwise from north).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


@dataclass(frozen=True)
class Goal:
    """Fly to a point and hold there; `speed_m_s` caps the approach (None: the vehicle's limit),
    `yaw_ned_rad` None keeps the present heading."""

    vehicle_id: str
    seq: int
    north_m: float
    east_m: float
    down_m: float
    yaw_ned_rad: float | None = None
    speed_m_s: float | None = None


@dataclass(frozen=True)
class TrajectoryPoint:
    t_s: float  # from the trajectory's start
    north_m: float
    east_m: float
    down_m: float
    yaw_ned_rad: float | None = None


@dataclass(frozen=True)
class Trajectory:
    """Timed points, splined as CSV trajectories are; the first point's t_s is 0."""

    vehicle_id: str
    seq: int
    points: tuple[TrajectoryPoint, ...]


@dataclass(frozen=True)
class Hold:
    """Stop where the reference is (decelerating within the limits) and hold."""

    vehicle_id: str
    seq: int


@dataclass(frozen=True)
class Land:
    """End the live flight: hand back with a landing."""

    vehicle_id: str
    seq: int


Command = Goal | Trajectory | Hold | Land


@dataclass(frozen=True)
class Refusal:
    """Why a command was not accepted: `kind` is one of REFUSAL_KINDS, `reason` a sentence."""

    kind: str
    reason: str


REFUSAL_KINDS = (
    "malformed",  # not JSON / bad CDR / wrong type / missing or extra field
    "non_finite",  # NaN or inf anywhere
    "wrong_vehicle",  # for another vehicle id
    "geofence",  # outside the vehicle file's or --fence geofence
    "min_altitude",  # below [safety] min_altitude_m
    "too_fast",  # asks more speed or acceleration than the vehicle's limits
    "not_flying",  # arrived before the vehicle is live (take-off / approach) or after the end
)


@dataclass(frozen=True)
class Ack:
    """The answer to one command."""

    vehicle_id: str
    seq: int
    accepted: bool
    kind: str  # "goal", "trajectory", "hold", "land"
    refusal: Refusal | None = None


class LiveState(enum.Enum):
    HOLDING = "holding"  # no goal, or arrived and told to hold
    MOVING = "moving"  # flying towards a goal or along a trajectory
    ARRIVED = "arrived"  # within the tolerance of the last goal / the trajectory's end
    LANDING = "landing"  # a land request is being carried out
