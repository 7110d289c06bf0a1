"""`offboard run --live` against `sitl-plant` (its default disturbance): real processes, real UDP,
a real Zenoh session, the real CLI (`offboard goto/land`) and an independent ROS 2 publisher.

One adaptive_mod flight checks most things in turn: four goals, each held after its arrival;
a refusal of every class with the flight unaffected; a goal replaced mid-way (the reference C2 at
the switch, the command free of jumps); a PoseStamped goal and a Path from a plain Zenoh session
as rmw_zenoh would send them; the sender's silence (--live-timeout) held within one period; and
a land request. A nominal flight flies the same four goals for comparison."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import pytest

from offboard.ports import free_port
from tests.conftest import CONFIG, wait_for
from tests.integration import ros2_publisher as ros2
from tests.integration.live_flight import GOALS, LiveFlight, enu, fly_four_goals, four_goal_figures, trace_arrays

pytestmark = pytest.mark.integration

SPEEDUP = 2.0
TIMEOUT_S = 10.0  # --live-timeout (scenario seconds)
PERIOD_S = 1 / 30
NOMINAL_GOAL_WALL_S = 4.0  # each goal's time in the nominal flight (8 s of flight at 2x)
HOLD_WALL_S = 1.5  # after each arrival, before the next goal (3 s of flight at 2x)
FENCE = '\n[safety.geofence]\nkind = "box"\nx_m = [-15.0, 15.0]\ny_m = [-15.0, 15.0]\nz_max_m = 20.0\n'


def arrived_at(state: dict, target_enu) -> bool:
    return state["state"] == "arrived" and np.allclose(state.get("target_enu_m") or [np.nan] * 3, target_enu, atol=1e-3)


@pytest.fixture
def flights():
    """Every LiveFlight made in the test, its Zenoh session closed at the end whatever happened."""
    made = []
    yield made
    for f in made:
        f.close()


def sitl_flight(spawn, instance, tmp_path, controller, vid, *extra, tolerance_m=0.1):
    """sitl-plant (default disturbance) and a live flight on it, fenced in 15 m either way."""
    config = tmp_path / "m100-fenced.toml"
    config.write_text((CONFIG / "m100.toml").read_text() + FENCE)
    plant = spawn(
        "sitl_plant.cli",
        "--instance",
        str(instance),
        "--speedup",
        str(SPEEDUP),
        "--gcs-target",
        f"127.0.0.1:{free_port()}",
    )
    link = ("--instance", str(instance), "--speedup", str(SPEEDUP), "--solver", "rti")
    f = LiveFlight(spawn, tmp_path, controller, vid, config, link, *extra, tolerance_m=tolerance_m)
    f.plant = plant
    return f


@pytest.mark.slow
def test_live_adaptive_mod_goals_refusals_switch_ros2_timeout_land(spawn, free_instance, tmp_path, flights):
    f = sitl_flight(spawn, free_instance(), tmp_path, "adaptive_mod", "v9", "--ros2", "--live-timeout", str(TIMEOUT_S))
    flights.append(f)
    f.wait_live()
    # 1. four goals with the real CLI, each waited for
    fly_four_goals(f, HOLD_WALL_S)
    # 2. a refusal of every class; the vehicle keeps holding the last goal
    rc_fence, out_fence = f.goto(20.0, 0.0, -3.0, wait=False)
    rc_floor, out_floor = f.goto(0.0, 0.0, -0.2, wait=False)
    rc_fast, out_fast = f.goto(1.0, 0.0, -3.0, "--speed", "50", wait=False)
    assert (rc_fence, rc_floor, rc_fast) == (3, 3, 3), (out_fence, out_floor, out_fast)
    assert "geofence" in out_fence and "min_altitude" in out_floor and "too_fast" in out_fast
    f.put("goal", json.dumps({"vehicle_id": "other", "seq": 501, "north_m": 1, "east_m": 0, "down_m": -3}).encode())
    f.put("goal", b'{"vehicle_id": "v9", "seq": 502, "north_m": NaN, "east_m": 0, "down_m": -3}')
    f.put("goal", b'{"vehicle_id": "v9", "seq": 503, "north_m": ')
    f.put("trajectory", b"[1, 2, 3]")
    for seq, kind in ((501, "wrong_vehicle"), (502, "non_finite")):
        ack = f.ack_for(seq)
        assert ack and not ack["accepted"] and ack["refusal"]["kind"] == kind, (seq, ack)
    assert f.state_where(lambda s: s.get("refused", {}).get("goal", {}).get("malformed"), 10)
    # 3. a goal replaced mid-way, then the replacement waited for
    rc, out = f.goto(6.0, 6.0, -3.0, wait=False)  # 8.5 m away: several seconds under way
    assert rc == 0, out
    time.sleep(0.6)
    rc, out = f.goto(0.0, 2.0, -3.5)
    assert rc == 0, out
    # 4. ROS 2: a PoseStamped goal, then a Path, from an independent plain Zenoh session
    assert ros2.wait_for_subscriber(f.session, "v9", "goal_pose", 20.0)
    assert ros2.wait_for_subscriber(f.session, "v9", "plan", 20.0)
    ros2.publish_goal_pose(f.session, "v9", 1.0, 1.0, -3.0, 0.0, seq=9001)
    assert f.state_where(lambda s: arrived_at(s, enu(1.0, 1.0, -3.0))), f.run.output()[-3000:]
    path = [(0.0, 1.0, 1.0, -3.0, 0.0)] + [
        (2.0 * k, 1.0 + 0.8 * math.sin(0.5 * k), 1.0 + 0.4 * k, -3.0, 0.0) for k in range(1, 6)
    ]
    ros2.publish_plan(f.session, "v9", path, seq=9002)
    assert f.state_where(lambda s: arrived_at(s, enu(*path[-1][1:4]))), f.run.output()[-3000:]
    # 5. silence: a hold within one period of --live-timeout
    assert f.state_where(lambda s: s.get("why") == "timeout" and s["t_s"] > 0, 20)
    assert wait_for(lambda: f.run.output().count(f"no command for {TIMEOUT_S:g} s") >= 1, 5)
    # 6. land: the landing hand-back
    rc, out = f.cli("land", "--wait", "--timeout", "20")
    assert rc == 0, out
    rc, log, r, cols = f.finish()
    assert rc == 0, log
    assert "land requested" in log and "landed and disarmed" in log, log[-3000:]
    live = r["live"]
    print(json.dumps({k: live[k] for k in ("accepted", "refused", "timeouts")}, indent=1))

    # the four goals: every one arrived and held
    goals, errs = four_goal_figures(r, cols)
    print("adaptive_mod arrivals", [(a["seq"], a["t_arrived_s"] - a["t_command_s"]) for a in goals])
    print("adaptive_mod hold error after arrival [m]", np.round(errs, 4).tolist())
    assert max(errs) < 0.45  # the plant's time-varying disturbance moves it a little while it holds

    # the refusals: counted by class, none touched the reference (one switch per accepted input)
    refused = live["refused"]
    for kind in ("geofence", "min_altitude", "too_fast", "wrong_vehicle", "non_finite", "malformed"):
        assert refused.get(kind, 0) >= 1, (kind, refused)
    accepted_inputs = sum(live["accepted"].get(k, 0) for k in ("goal", "trajectory", "hold"))
    assert len(live["switches"]) == accepted_inputs
    t, eta, ref, mu = trace_arrays(cols)
    t_refusals = (live["arrivals"][3]["t_arrived_s"] + 0.5, live["switches"][4]["t_s"])  # goal 4 held, refused
    during = (t > t_refusals[0]) & (t < t_refusals[1])
    assert np.linalg.norm(eta[during] - enu(*GOALS[3]), axis=1).max() < 0.2

    # the replaced goal: the reference C2 at the switch, the command free of jumps
    replaced = live["switches"][5]
    assert replaced["moving"], replaced
    assert replaced["jump_m"] < 1e-6 and replaced["jump_m_s"] < 1e-6 and replaced["jump_m_s2"] < 1e-6
    dmu = np.abs(np.diff(mu[:, :3], axis=0)).max(axis=1)
    near = np.abs(t[1:] - replaced["t_s"]) < 0.5
    moving = (t[1:] > live["switches"][4]["t_s"]) & (t[1:] < live["arrivals"][4]["t_arrived_s"])
    print(
        f"max |dmu| per period: near the switch {dmu[near].max():.3f}, elsewhere moving {dmu[moving & ~near].max():.3f}"
    )
    assert dmu[near].max() <= 1.5 * dmu[moving & ~near].max()

    # ROS 2: the pose and the path flown; the path's tracking error
    traj = next(a for a in live["arrivals"] if a["kind"] == "trajectory")
    on_path = (t >= traj["t_command_s"]) & (t <= traj["t_reference_s"])
    rmse = float(np.sqrt((np.linalg.norm(eta[on_path] - ref[on_path], axis=1) ** 2).mean()))
    print(f"ROS 2 path tracking RMSE {rmse:.3f} m over {traj['t_reference_s'] - traj['t_command_s']:.1f} s")
    assert rmse < 0.1

    # silence: every timeout a hold within one period of it
    assert live["timeouts"]
    for to in live["timeouts"]:
        assert TIMEOUT_S <= to["silent_s"] <= TIMEOUT_S + PERIOD_S + 1e-3, to
    assert r["stop_reason"] == "completed"
    f.plant.stop()


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("OFFBOARD_BASELINES"),
    reason="nominal's offset on live goals, the comparison figure: set OFFBOARD_BASELINES=1",
)
def test_live_nominal_four_goals_for_comparison(spawn, free_instance, tmp_path, flights):
    """nominal has no estimator: against the plant's disturbance it settles off each goal, so the
    goals are sent for a fixed time each (no --wait) and its offset is reported."""
    f = sitl_flight(spawn, free_instance(), tmp_path, "nominal", "v8", tolerance_m=0.3)
    flights.append(f)
    f.wait_live()
    for n, e, d in GOALS:
        rc, out = f.goto(n, e, d, wait=False)
        assert rc == 0, out
        time.sleep(NOMINAL_GOAL_WALL_S)
    rc, out = f.cli("land", "--wait", "--timeout", "20")
    assert rc == 0, out
    rc, log, r, cols = f.finish()
    assert rc == 0, log
    t, eta, _, _ = trace_arrays(cols)
    starts = [s["t_s"] for s in r["live"]["switches"]] + [float(t[-1])]
    offsets = []
    for i, goal in enumerate(GOALS):  # the last second of each goal's time
        window = (t >= starts[i + 1] - 1.0) & (t < starts[i + 1])
        offsets.append(float(np.linalg.norm(eta[window] - enu(*goal), axis=1).mean()))
    print("nominal offset from each goal [m]", np.round(offsets, 3).tolist())
    assert len(r["live"]["switches"]) == 4 and all(np.isfinite(offsets))
    assert "landed and disarmed" in log
    f.plant.stop()
