"""Live commands: strict JSON parsing (every refusal names its field) and the safety checks.

Property tests: no payload makes parse_json raise; a command sent as to_json reads back equal."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightspec.vehicle import Geofence, SafetySpec
from offboard.live.commands import (
    KINDS,
    REFUSAL_KINDS,
    Ack,
    Goal,
    Hold,
    Land,
    Refusal,
    Trajectory,
    TrajectoryPoint,
    ack_from_json,
    ack_to_json,
    parse_json,
    seq_of,
    to_json,
    validate,
)

VID = "px4-1"
FUZZ = settings(max_examples=300, deadline=2000, database=None, suppress_health_check=list(HealthCheck))
GOAL = {"vehicle_id": VID, "seq": 3, "north_m": 2, "east_m": 0, "down_m": -3, "yaw_ned_rad": 0.5, "speed_m_s": 1.0}
CSV = "# a comment\nt_s,x_m,y_m,z_m,yaw_rad\n1.0,0.0,0.0,2.0,0.0\n3.0,1.0,2.0,2.5,0.0\n"


def _p(obj) -> bytes:
    return json.dumps(obj).encode()


def test_goal_parses_every_field():
    assert parse_json("goal", _p(GOAL), VID) == Goal(VID, 3, 2.0, 0.0, -3.0, 0.5, 1.0)
    bare = {k: GOAL[k] for k in ("vehicle_id", "seq", "north_m", "east_m", "down_m")}
    assert parse_json("goal", _p(bare), VID) == Goal(VID, 3, 2.0, 0.0, -3.0, None, None)


def test_hold_land():
    assert parse_json("hold", _p({"vehicle_id": VID, "seq": 1}), VID) == Hold(VID, 1)
    assert parse_json("land", _p({"vehicle_id": VID, "seq": 2}), VID) == Land(VID, 2)


def test_trajectory_points_times_count_from_start():
    body = {"vehicle_id": VID, "seq": 4, "points": [{"t_s": 1, "north_m": 0, "east_m": 0, "down_m": -2},
                                                    {"t_s": 2.5, "north_m": 1, "east_m": 0, "down_m": -2,
                                                     "yaw_ned_rad": 0.1}]}  # fmt: skip
    got = parse_json("trajectory", _p(body), VID)
    assert got == Trajectory(
        VID, 4, (TrajectoryPoint(0.0, 0.0, 0.0, -2.0, None), TrajectoryPoint(1.5, 1.0, 0.0, -2.0, 0.1))
    )


def test_trajectory_csv_uses_the_csv_reader_enu_to_ned():
    got = parse_json("trajectory", _p({"vehicle_id": VID, "seq": 5, "csv": CSV}), VID)
    assert isinstance(got, Trajectory)
    a, b = got.points
    assert (a.t_s, b.t_s) == (0.0, 2.0)
    assert (b.north_m, b.east_m, b.down_m) == (2.0, 1.0, -2.5)  # ENU x east, y north, z up
    assert b.yaw_ned_rad == pytest.approx(math.pi / 2)  # ENU yaw 0 (east) is NED yaw +pi/2


@pytest.mark.parametrize(
    "kind, body, refusal_kind, names",
    [
        ("goal", {**GOAL, "extra": 1}, "malformed", "'extra'"),
        ("goal", {k: v for k, v in GOAL.items() if k != "down_m"}, "malformed", "'down_m'"),
        ("goal", {**GOAL, "north_m": "2"}, "malformed", "'north_m'"),
        ("goal", {**GOAL, "north_m": True}, "malformed", "'north_m'"),
        ("goal", {**GOAL, "seq": 1.5}, "malformed", "'seq'"),
        ("goal", {**GOAL, "seq": -1}, "malformed", "'seq'"),
        ("goal", {**GOAL, "vehicle_id": 7}, "malformed", "'vehicle_id'"),
        ("goal", {**GOAL, "speed_m_s": 0}, "malformed", "'speed_m_s'"),
        ("goal", {**GOAL, "east_m": 10**400}, "non_finite", "'east_m'"),
        ("goal", {**GOAL, "vehicle_id": "px4-2"}, "wrong_vehicle", "'px4-2'"),
        ("goal", [1, 2], "malformed", "JSON object"),
        ("hold", {"vehicle_id": VID, "seq": 1, "north_m": 0}, "malformed", "'north_m'"),
        ("trajectory", {"vehicle_id": VID, "seq": 1}, "malformed", "'points' or 'csv'"),
        ("trajectory", {"vehicle_id": VID, "seq": 1, "points": [], "csv": CSV}, "malformed", "'points' or 'csv'"),
        ("trajectory", {"vehicle_id": VID, "seq": 1, "points": [{"t_s": 0}]}, "malformed", "points[0]"),
        ("trajectory", {"vehicle_id": VID, "seq": 1, "csv": "t_s,x_m\n0,1\n"}, "malformed", "missing column"),
        ("trajectory", {"vehicle_id": VID, "seq": 1, "csv": CSV.replace("3.0,", "0.5,")}, "malformed", "t_s"),
        ("trajectory", {"vehicle_id": VID, "seq": 1, "csv": 3}, "malformed", "'csv'"),
        (
            "trajectory",
            {
                "vehicle_id": VID,
                "seq": 1,
                "points": [
                    {"t_s": 0, "north_m": 0, "east_m": 0, "down_m": -2},
                    {"t_s": 0, "north_m": 0, "east_m": 0, "down_m": -2},
                ],
            },
            "malformed",
            "points[1].t_s",
        ),  # fmt: skip
        ("fly", {"vehicle_id": VID, "seq": 1}, "malformed", "'fly'"),
    ],
)
def test_refusals_name_the_field(kind, body, refusal_kind, names):
    got = parse_json(kind, _p(body), VID)
    assert isinstance(got, Refusal), got
    assert got.kind == refusal_kind and names in got.reason, got


@pytest.mark.parametrize("raw", [b"", b"{", b"\xff\xfe", b'{"a": 1', b"null", b"3"])
def test_not_json_is_malformed(raw):
    got = parse_json("goal", raw, VID)
    assert isinstance(got, Refusal) and got.kind == "malformed"


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_nan_inf_tokens_are_non_finite(token):
    raw = json.dumps(GOAL).replace('"north_m": 2', f'"north_m": {token}').encode()
    got = parse_json("goal", raw, VID)
    assert got.kind == "non_finite"


def test_seq_of_reads_refused_payloads():
    assert seq_of(_p({**GOAL, "extra": 1, "seq": 9})) == 9
    assert seq_of(b"garbage") == -1
    assert seq_of(_p({"seq": True})) == -1


def test_ack_round_trip():
    for ack in (Ack(VID, 3, True, "goal"), Ack(VID, 4, False, "land", Refusal("geofence", "out"))):
        assert ack_from_json(ack_to_json(ack)) == ack


# --- validate ------------------------------------------------------------------------------------

FENCE = Geofence(kind="box", z_max_m=10.0, x_m=(-5.0, 5.0), y_m=(-2.0, 20.0))  # ENU: x east, y north
SAFETY = SafetySpec(min_altitude_m=0.5, geofence=FENCE)


def test_validate_accepts_inside():
    assert validate(Goal(VID, 1, 10.0, 4.0, -3.0), SAFETY) is None
    assert validate(Hold(VID, 1), SAFETY) is None and validate(Land(VID, 1), SAFETY) is None


def test_validate_fence_is_checked_in_enu():
    # north 10 is inside (y up to 20) but east 10 is not (x up to 5): the frames are not swapped
    assert validate(Goal(VID, 1, 10.0, 10.0, -3.0), SAFETY).kind == "geofence"
    assert validate(Goal(VID, 1, -3.0, 0.0, -3.0), SAFETY).kind == "geofence"  # y min -2
    assert validate(Goal(VID, 1, 0.0, 0.0, -11.0), SAFETY).kind == "geofence"  # above the ceiling
    # an explicit fence (--fence) wins over the vehicle file's
    wide = Geofence(kind="cylinder", z_max_m=50.0, center_m=(0.0, 0.0), radius_m=100.0)
    assert validate(Goal(VID, 1, 10.0, 10.0, -3.0), SAFETY, wide) is None


def test_validate_min_altitude():
    r = validate(Goal(VID, 1, 0.0, 0.0, -0.3), SAFETY)
    assert r.kind == "min_altitude" and "0.3" in r.reason
    traj = Trajectory(VID, 2, (TrajectoryPoint(0, 0, 0, -2), TrajectoryPoint(1, 0, 0, 0.2)))
    r = validate(traj, SAFETY)
    assert r.kind == "min_altitude" and "point 1" in r.reason


def test_validate_too_fast():
    assert validate(Goal(VID, 1, 1.0, 0.0, -3.0, speed_m_s=3.0), SAFETY, max_speed_m_s=2.0).kind == "too_fast"
    assert validate(Goal(VID, 1, 1.0, 0.0, -3.0, speed_m_s=2.0), SAFETY, max_speed_m_s=2.0) is None
    traj = Trajectory(VID, 2, (TrajectoryPoint(0, 0, 0, -2), TrajectoryPoint(1, 3, 0, -2)))  # 3 m/s
    assert validate(traj, SAFETY, max_speed_m_s=2.0).kind == "too_fast"
    assert validate(traj, SAFETY, max_speed_m_s=3.5) is None
    r = validate(traj, SAFETY, limits_check=lambda cmd: "needs 4 m/s^2")
    assert r == Refusal("too_fast", "needs 4 m/s^2")


# --- properties ----------------------------------------------------------------------------------

_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=5),
    max_leaves=20,
)
_field_names = st.sampled_from(["vehicle_id", "seq", "north_m", "east_m", "down_m", "yaw_ned_rad", "speed_m_s",
                                "points", "csv", "t_s", "x"])  # fmt: skip
_near = st.dictionaries(_field_names, _json | st.just(VID) | st.just(CSV), max_size=8)


@FUZZ
@given(kind=st.sampled_from([*KINDS, "x"]), raw=st.binary(max_size=200))
def test_no_bytes_crash_parse_json(kind, raw):
    got = parse_json(kind, raw, VID)
    assert isinstance(got, (Goal, Trajectory, Hold, Land, Refusal))
    if isinstance(got, Refusal):
        assert got.kind in REFUSAL_KINDS and got.reason


@FUZZ
@given(kind=st.sampled_from(KINDS), body=_near | _json)
def test_no_json_crashes_parse_json(kind, body):
    raw = json.dumps(body, allow_nan=True).encode()
    got = parse_json(kind, raw, VID)
    if isinstance(got, Refusal):
        assert got.kind in REFUSAL_KINDS and got.reason
    else:
        assert got.vehicle_id == VID
        for f in ("north_m", "east_m", "down_m", "yaw_ned_rad", "speed_m_s"):
            v = getattr(got, f, None)
            assert v is None or math.isfinite(v)


_finite = st.floats(-1e6, 1e6, allow_nan=False)


@FUZZ
@given(n=_finite, e=_finite, d=_finite, yaw=st.none() | _finite, seq=st.integers(0, 2**63 - 1))
def test_goal_round_trips(n, e, d, yaw, seq):
    goal = Goal(VID, seq, n, e, d, yaw, None)
    assert parse_json("goal", to_json(goal), VID) == goal
