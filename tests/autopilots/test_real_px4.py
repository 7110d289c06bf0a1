"""`offboard run` on a real PX4 (SITL, SIH quadrotor, PX4's default parameters), end to end.

Needs OFFBOARD_PX4_SITL (the px4-sih folder; skipped with the reason otherwise). One PX4 boots for
the module (~5 s); the flight is the paper reference, shortened to 25 s, with the controller a user
gets by default (adaptive_mod) and the vehicle file identified on this autopilot. Real time only
(SIH has no lockstep): about 50 s in all.

Tolerance: 0.8 m after 10 s (adaptive_mod, the velocity bias of px4-sih.toml taken out,
docs/autopilots.md section 5), about 2-3x what these flights track to: the 10 s window of a 25 s
flight is the steepest part of the reference.
"""

from __future__ import annotations

import pytest

from offboard.config import load_config
from tests.autopilots.autopilots import check_flight, px4_sih  # noqa: F401  (module fixture)
from tests.conftest import CONFIG

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
DURATION_S = 25.0


def test_adaptive_mod_flies_the_paper_reference_on_real_px4(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "report"
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4_sih.instance),
        "--config",
        str(VEHICLE),
        "--duration",
        str(DURATION_S),
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *px4_sih.arm_flags,
    )
    rc = run.wait(timeout=150)
    out = run.output()
    assert rc == 0, out + px4_sih.log()[-3000:]
    # the PX4 flow, in order: sysid from the heartbeat (instance + 1), OFFBOARD, armed, start, hand-back
    order = [
        out.index(s)
        for s in (
            f"vehicle {px4_sih.sysid}/1: px4",
            "vehicle in OFFBOARD",
            "] armed",
            "at the start",
            "scenario done",
            "vehicle in AUTO.LOITER",
        )
    ]
    assert order == sorted(order), out
    check_flight(report, "adaptive_mod", DURATION_S, 0.8, "real PX4", load_config(VEHICLE).controller.mu_max)
