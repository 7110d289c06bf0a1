"""One scenario clock, over the wire: `offboard run --report` against `sitl-plant --zenoh` (paper disturbance).

The plant's disturbance clock starts at the companion's t = 0 (NAMED_VALUE_FLOAT scn_t), the report
carries the applied d the plant publishes, and its steps sit where the in-process experiment has them
(5/10/15/20/25 s). After the hand-back the plant holds against the same disturbance for 60 s."""

from __future__ import annotations

import csv
import math
import time

import numpy as np
import pytest

from offboard.ports import free_port
from tests.conftest import CONFIG
from tests.integration.mavclient import Client

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 4.0
DURATION_S = 27.0  # past the last x step (25 s)
STEPS_S = (5.0, 10.0, 15.0, 20.0, 25.0)
PAPER = CONFIG / "scenarios" / "paper.toml"


def _d_rows(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    d = np.array([[float(r[f"d_true_mu_{a}"]) for a in ("x", "y", "z", "yaw")] for r in rows])
    return t, d


def _step_times(t, d_x):
    """Times at which d_x jumps by more than 0.3 between two samples."""
    jumps = np.flatnonzero(np.abs(np.diff(d_x)) > 0.3)
    return t[jumps + 1]


def test_report_disturbance_on_the_scenario_clock_and_hold_after_hand_back(spawn, free_instance, tmp_path):
    inst = free_instance()
    gcs_port = free_port()
    gcs = Client(f"udpin:127.0.0.1:{gcs_port}", sysid=255, compid=190)
    plant = spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--bind",
        "127.0.0.1",
        "--speedup",
        str(SPEEDUP),
        "--gcs-target",
        f"127.0.0.1:{gcs_port}",
        "--zenoh",
    )
    report = tmp_path / "report"
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(inst),
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--controller",
        "adaptive_mod",
        "--scenario",
        str(PAPER),
        "--duration",
        str(DURATION_S),
        "--connect-timeout",
        "30",
        "--report",
        str(report),
        "--arm",
    )
    try:
        rc = run.wait(timeout=150)
        t_back = time.monotonic()
        assert rc == 0, run.output()[-3000:] + plant.output()[-2000:]
        # -- the plant holds where it was handed back, against the disturbance, for 60 s (15 s at 4x)
        time.sleep(1.0)  # the hold settles from the last command
        start = gcs.latest("LOCAL_POSITION_NED")
        worst = 0.0
        while time.monotonic() - t_back < 1.0 + 60.0 / SPEEDUP:
            time.sleep(0.1)
            p = gcs.latest("LOCAL_POSITION_NED")
            worst = max(worst, math.dist((p.x, p.y, p.z), (start.x, start.y, start.z)))
        hb = gcs.latest("HEARTBEAT")
    finally:
        gcs.close()
    print(f"hold after hand-back: worst {worst:.3f} m from the hand-back point over 60 s (paper disturbance)")
    assert hb.custom_mode == (4 << 16 | 3 << 24) and hb.base_mode & 128  # AUTO.LOITER, armed
    assert worst < 0.5
    assert "applied by the plant" in (report / "results.json").read_text()
    assert (report / "disturbance_estimates.png").exists()
    # -- the report's applied d is the in-process experiment's d: same steps, same values
    import argparse

    from flightspec import load_scenario
    from offboard.commands.solver_option import apply_solver
    from offboard.config import load_config
    from offboard.controllers import ControllerKind
    from offboard.experiment.runner import RunSettings, run_closed_loop

    config = apply_solver(load_config(), argparse.Namespace(solver="rti"))
    ref = run_closed_loop(ControllerKind.NOMINAL, config, load_scenario(PAPER), RunSettings(DURATION_S))
    t_ref, d_ref = ref.array("t"), ref.array("d_true")
    t_fly, d_fly = _d_rows(report / "adaptive_mod.csv")
    known = np.isfinite(d_fly).all(axis=1)
    assert known.mean() > 0.97, f"applied d known in {known.mean():.0%} of the report rows"
    steps_ref, steps_fly = _step_times(t_ref, d_ref[:, 0]), _step_times(t_fly[known], d_fly[known, 0])
    print(f"x steps: in-process {np.round(steps_ref, 3).tolist()}, flight report {np.round(steps_fly, 3).tolist()}")
    np.testing.assert_allclose(steps_ref, STEPS_S, atol=0.04)  # one 30 Hz period
    # + the one-way latency of scn_t (x4 at --speedup 4) and the plant's 30 Hz truth
    np.testing.assert_allclose(steps_fly, STEPS_S, atol=0.15)
    # away from the steps the two agree (y, z, yaw are smooth or slow: the truth's 33 ms age is small)
    jumps = np.concatenate([STEPS_S, t_ref[1:][np.any(np.abs(np.diff(d_ref, axis=0)) > 0.05, axis=1)]])
    away = known & (np.min(np.abs(t_fly[:, None] - jumps[None, :]), axis=1) > 0.15)
    d_ref_at = np.column_stack([np.interp(t_fly[away], t_ref, d_ref[:, i]) for i in range(4)])
    diff = np.abs(d_fly[away] - d_ref_at)
    err, typical = diff.max(axis=0), np.median(diff, axis=0)
    print(
        f"report vs in-process applied d, away from steps: max |diff| per axis {np.round(err, 4).tolist()}, "
        f"median {np.round(typical, 4).tolist()}"
    )
    # x and yaw piecewise constant away from their jumps: exact; y and z change by up to
    # 0.3 /s and a row takes the newest sample at or before its t.
    # Under the suite's load (three workers beside real autopilots) a few rows may take a truth
    # sample more than 0.15 s old, across a step: late, not wrong, so the
    # exact match is asked of 97 % of the rows and the typical error of all
    late = np.mean(np.any(diff > 0.1, axis=1))
    exact = np.mean((diff[:, 0] < 1e-6) & (diff[:, 3] < 1e-6))
    print(f"rows with a late sample: {late:.1%}, exact in x and yaw: {exact:.1%}")
    assert exact >= 0.97 and late <= 0.03
    assert typical[0] < 1e-6 and typical[3] < 1e-6 and max(typical[1], typical[2]) < 0.01
    plant.stop()
