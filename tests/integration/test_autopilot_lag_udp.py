"""Over the wire: `sitl-plant` with an ArduPilot-like velocity loop (dead time, acceleration
and jerk limits), flown by `offboard run` as two processes: the observer-based controllers stay
stable (few steps at a bound, the in-flight limit-cycle guard never steps in) and beat nominal.

What is not asserted, and why:
- The chatter metric's spectral flag (`limit_cycle_hz`). The paper's x disturbance (steps every
  5 s) is inside this 30 s window since the disturbance runs on the scenario clock; the command
  that only cancels it, -d_x, peaks just above the metric's 0.2 Hz floor with an amplitude close
  to the flag's threshold (0.1 mu_max), and so does adaptive_mod's: the metric flags the
  disturbance rejection itself, on either side of its threshold. The guard (controllers/guard.py)
  also asks for the swing to cost tracking error and to repeat; it is the detector held here.
- The failsafes: a 2-core machine shared with the suite stalls a process for up to a second now
  and then. With the defaults each stall becomes a zero-velocity command under the paper's 3 m/s
  disturbance, whose recovery swing the guard then takes for a limit cycle, or the plant's
  offboard-loss RTL ends the flight. Here they are widened as in the rigid-body tests:
  staleness 1 s, heartbeat 6 s, offboard loss 3 s."""

from __future__ import annotations

import pytest

from tests.conftest import CONFIG
from tests.integration.test_run import PAPER, results, start_plant, start_run

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "arducopter-like.toml"
DURATION_S = 30.0
ROBUST_TO_STALLS = ("--stale-after", "1.0", "--heartbeat-timeout", "6")


def _start_pair(spawn, free_instance, tmp_path, controller):
    inst = free_instance()
    plant = start_plant(spawn, inst, "--config", str(VEHICLE), "--offboard-timeout", "3")
    run = start_run(
        spawn,
        inst,
        "--config",
        str(VEHICLE),
        "--controller",
        controller,
        "--scenario",
        str(PAPER),
        "--duration",
        str(DURATION_S),
        "--report",
        str(tmp_path / controller),
        *ROBUST_TO_STALLS,
    )
    return plant, run


def test_arducopter_like_plant_over_udp(spawn, free_instance, tmp_path):
    # both pairs fly at once (distinct instances): half the wall time
    pairs = {c: _start_pair(spawn, free_instance, tmp_path, c) for c in ("nominal", "adaptive_mod")}
    flown = {}
    for controller, (plant, run) in pairs.items():
        rc = run.wait(timeout=150)
        assert rc == 0, run.output()[-3000:] + plant.output()[-2000:]
        flown[controller] = results(tmp_path / controller)[1]
    am = flown["adaptive_mod"]
    assert am["stop_reason"] == "completed", am.get("stop_message")
    assert max(am["chatter"]["at_bound_fraction"]) <= 0.05, am["chatter"]
    assert am["guard"]["events"] == [], am["guard"]
    # nominal trails by far more than this factor, in-process as over UDP
    assert flown["nominal"]["pos_rmse_after_10s_m"] >= 2 * am["pos_rmse_after_10s_m"], {
        k: v["pos_rmse_after_10s_m"] for k, v in flown.items()
    }
