"""A stalled companion on a real PX4 (SITL, SIH quadrotor, PX4's defaults: COM_OF_LOSS_T 1 s, then
RTL without RC): SIGSTOP for 3 s while PX4 fails over, then SIGCONT. The companion must end stopped
and PX4 stay in the mode its failsafe chose (a setpoint stream coming back would clear PX4's failsafe
and return it to OFFBOARD). PX4's mode is read afterwards by a judge of our own on the companion's
link (PX4 sends its HEARTBEAT and CURRENT_MODE there). A 0.3 s stall flies on. One PX4 boot per test
(~5 s); real time only (SIH has no lockstep). Needs OFFBOARD_PX4_SITL; skipped with the reason otherwise."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

from tests.autopilots.autopilots import claim_px4
from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import Client

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
PX4_OFFBOARD = 6 << 16


def _fly(px4, spawn, report, duration_s):
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4.instance),
        "--config",
        str(VEHICLE),
        "--duration",
        str(duration_s),
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *px4.arm_flags,
    )
    assert wait_for(lambda: "at the start" in run.output(), 120), run.output() + px4.log()[-2000:]
    time.sleep(2.0)
    return run


def _stall(run, seconds):
    os.kill(run.popen.pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(run.popen.pid, signal.SIGCONT)
    t_cont = time.monotonic()
    logged = None
    while time.monotonic() - t_cont < 5.0:
        if "no control period for" in run.output():
            logged = time.monotonic()
            break
        time.sleep(0.002)
    return t_cont, logged


def _judge_modes(px4, seconds):
    """PX4's own HEARTBEAT / CURRENT_MODE custom modes on the companion's link, the companion gone."""
    judge = Client(px4.companion_url, sysid=255, compid=190)
    try:
        assert judge.wait_heartbeat(10) is not None
        t0 = time.monotonic()
        time.sleep(seconds)
        return [m.custom_mode for _, m in judge.since(t0 - 0.5, "HEARTBEAT")]
    finally:
        judge.close()


def test_stall_3s_real_px4_stays_in_its_failsafe(spawn, tmp_path):
    px4 = claim_px4(tmp_path)
    try:
        px4.start()
        run = _fly(px4, spawn, tmp_path / "r", 60)
        t_cont, logged = _stall(run, 3.0)
        rc = run.wait(timeout=30)
        t_exit = time.monotonic()
        out = run.output()
        print(out[-2500:])
        assert rc == 4, out[-3000:] + px4.log()[-2000:]
        assert logged is not None and "process stalled?" in out
        m = re.search(r"while the companion was not running: now (\S+) ", out)
        assert m and m.group(1) != "OFFBOARD", out[-3000:]
        modes = _judge_modes(px4, 3.0)
        assert modes and PX4_OFFBOARD not in modes, modes
        r = json.loads((tmp_path / "r" / "results.json").read_text())["adaptive_mod"]
        assert r["stop_reason"] == "pilot_takeover"
        gap = max(r["gaps"]["gaps"], key=lambda g: g["duration_s"])
        assert gap["duration_s"] >= 2.9 and gap["held"] and gap["mode_after"] == m.group(1)
        print(
            f"real PX4, stall 3.0 s: gap {gap['duration_s']:.2f} s logged {logged - t_cont:.3f} s after "
            f"SIGCONT; PX4 in {gap['mode_after']} (from {gap['mode_from']} {gap['mode_known_after_s']:.3f} s "
            f"after resuming); exit {t_exit - t_cont:.2f} s after SIGCONT; first state "
            f"{gap.get('first_state_age_s')} s old ({gap.get('first_state_timed_by')}); "
            f"state timed by {r['gaps']['state_timed_by']}; judge saw modes {sorted(set(modes))}"
        )
    finally:
        px4.stop()


def test_stall_0_3s_real_px4_flies_on(spawn, tmp_path):
    px4 = claim_px4(tmp_path)
    try:
        px4.start()
        run = _fly(px4, spawn, tmp_path / "r", 10)
        t_cont, logged = _stall(run, 0.3)
        rc = run.wait(timeout=60)
        out = run.output()
        assert rc == 0, out[-3000:] + px4.log()[-2000:]
        assert logged is not None
        r = json.loads((tmp_path / "r" / "results.json").read_text())["adaptive_mod"]
        gap = max(r["gaps"]["gaps"], key=lambda g: g["duration_s"])
        assert 0.25 <= gap["duration_s"] < 0.5 and gap["outcome"] == "flew on"
        print(
            f"real PX4, stall 0.3 s: gap {gap['duration_s']:.2f} s logged {logged - t_cont:.3f} s after "
            f"SIGCONT, flew on in {gap['mode_after']}; state timed by {r['gaps']['state_timed_by']}"
        )
    finally:
        px4.stop()
