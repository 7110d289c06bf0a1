"""The real controller stack (in process, no network) flying a LiveReference: four goals, one of
them replacing another mid-way and one turning across +-pi, on the eq. (40) plant under the hover
scenario's constant push. adaptive_mod holds each goal; nominal keeps the disturbance's offset."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.runner import ClosedLoop, RunSettings
from offboard.live.reference import LiveLimits, LiveReference

REPO = Path(__file__).resolve().parents[3]
# (time applied s, target ENU + yaw); the third replaces the second mid-way
GOALS = (
    (3.0, (4.0, 0.0, 5.0, 0.0)),
    (16.0, (4.0, 4.0, 6.0, 1.5)),
    (19.0, (0.0, 4.0, 5.0, 3.0)),
    (33.0, (0.0, 0.0, 5.0, -2.8)),
)
DURATION_S = 48.0
SETTLE_S = 4.0  # after an arrival, before the hold is judged
# about 2.5x what was measured (docs/live.md, "Reference model")
HOLD_ERR_MAX_M = 0.004
HOLD_YAW_ERR_MAX_RAD = 0.0003
MOVING_ERR_MAX_M = 0.02
NOMINAL_OFFSET_MIN_M = 1.0


def fly_goals(kind: str, scenario_name: str = "hover") -> dict:
    """Per goal: arrival time and the largest position error over its hold (from SETTLE_S after
    the arrival to the next goal or the end)."""
    config = load_config(REPO / "config" / "m100.toml")
    scenario = load_scenario(REPO / "config" / "scenarios" / f"{scenario_name}.toml")
    limits = LiveLimits.from_vehicle(config.vehicle, config.controller.mu_max)
    live = LiveReference(scenario.eta0, 0.0, limits)
    scenario = replace(scenario, reference=live.reference, duration_s=DURATION_S)
    loop = ClosedLoop(ControllerKind(kind), config, scenario, RunSettings())
    pending = list(GOALS)
    arrivals, k = [], 0
    while not loop.done:
        t = k * loop.dt
        k += 1
        while pending and pending[0][0] <= t + 1e-9:
            t_goal, target = pending.pop(0)
            arrivals.append((t_goal, live.goto(t, target)))
        loop.step()
    t = loop.trace.array("t")
    eta = loop.trace.array("eta")
    ref = loop.trace.array("eta_ref")  # as the stack sampled it then (old pieces are pruned since)
    err = np.linalg.norm(eta[:, :3] - ref[:, :3], axis=1)
    yaw_err = np.abs((eta[:, 3] - ref[:, 3] + np.pi) % (2 * np.pi) - np.pi)
    out = []
    ends = [g[0] for g in GOALS[1:]] + [DURATION_S]
    for (t_goal, t_arr), t_end in zip(arrivals, ends):
        if t_arr > t_end:  # replaced before it arrived
            out.append({"goal_s": t_goal, "arrival_s": None, "hold_err_max_m": None})
            continue
        hold = (t >= t_arr + SETTLE_S) & (t < t_end)
        out.append(
            {
                "goal_s": t_goal,
                "arrival_s": round(t_arr, 2),
                "hold_err_max_m": float(err[hold].max()),
                "hold_yaw_err_max_rad": float(yaw_err[hold].max()),
            }
        )
    moving = t > GOALS[0][0]
    return {"goals": out, "err_max_m": float(err[moving].max()), "err_rms_m": float(np.sqrt((err[moving] ** 2).mean()))}


@pytest.mark.slow
def test_adaptive_mod_holds_each_live_goal_and_nominal_keeps_its_offset():
    results = {k: fly_goals(k) for k in ("adaptive_mod", "nominal")}
    for name, r in results.items():
        print(name, r)
    held = [g for g in results["adaptive_mod"]["goals"] if g["arrival_s"] is not None]
    assert len(held) == 3  # the second goal was replaced before it arrived
    for g in held:
        assert g["hold_err_max_m"] < HOLD_ERR_MAX_M, g
        assert g["hold_yaw_err_max_rad"] < HOLD_YAW_ERR_MAX_RAD, g
    assert results["adaptive_mod"]["err_max_m"] < MOVING_ERR_MAX_M  # while flying between goals too
    nominal = [g for g in results["nominal"]["goals"] if g["arrival_s"] is not None]
    assert min(g["hold_err_max_m"] for g in nominal) > NOMINAL_OFFSET_MIN_M  # the push's steady offset
