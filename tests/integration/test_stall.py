"""The companion stalls (SIGSTOP ... SIGCONT from outside) while `sitl-plant` (PX4 persona, its
default offboard-loss failsafe: RTL) flies on: the companion must see the gap in its own loop,
learn the mode from heartbeats read after it, and never override the failsafe. Real processes over
real UDP, at --speedup 1 so the stall is the time it names."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from tests.conftest import wait_for
from tests.integration.faultkit import PX4_OFFBOARD, read_truth, start_plant, start_run
from tests.integration.mavclient import free_port
from tests.integration.test_faults import _gcs_with_fast_heartbeat

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

PX4_AUTO_RTL = (4 << 16) | (5 << 24)


def _stall(run, seconds: float) -> tuple[float, float, float | None]:
    """SIGSTOP the companion for `seconds`, then SIGCONT -> (stopped at, continued at, gap logged at)
    (time.monotonic(); the log line is seen by polling its log file)."""
    pid = run.popen.pid
    os.kill(pid, signal.SIGSTOP)
    t_stop = time.monotonic()
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)
    t_cont = time.monotonic()
    logged = None
    while time.monotonic() - t_cont < 5.0:
        if "no control period for" in run.output():
            logged = time.monotonic()
            break
        time.sleep(0.002)
    return t_stop, t_cont, logged


def _fly(spawn, free_instance, tmp_path, duration):
    inst = free_instance()
    gcs_port = free_port()
    plant, truth = start_plant(spawn, inst, tmp_path, "--speedup", "1", gcs_port=gcs_port)
    gcs = _gcs_with_fast_heartbeat(gcs_port, inst)
    run = start_run(
        spawn,
        f"udpin:127.0.0.1:{14540 + inst}",
        tmp_path / "r",
        "--telemetry",
        "off",
        "--speedup",
        "1",
        controller="mod",
        duration=duration,
    )
    assert wait_for(lambda: "at the start" in run.output(), 90), run.output()
    time.sleep(2.0)
    assert gcs.latest("CURRENT_MODE").custom_mode == PX4_OFFBOARD
    return plant, truth, gcs, run


def _report(tmp_path) -> dict:
    return json.loads((tmp_path / "r" / "results.json").read_text())["mod"]


def test_stall_3s_companion_stops_and_the_plant_stays_in_rtl(spawn, free_instance, tmp_path):
    plant, truth, gcs, run = _fly(spawn, free_instance, tmp_path, duration=60)
    try:
        t_stop, t_cont, logged = _stall(run, 3.0)
        rc = run.wait(timeout=30)
        t_exit = time.monotonic()
        out = run.output()
        print(out[-2500:])
        assert logged is not None, "the gap was never logged"
        rtl = [t for t, m in gcs.since(t_stop, "CURRENT_MODE") if m.custom_mode == PX4_AUTO_RTL]
        assert rtl, "the plant did not fail over"
        time.sleep(2.0)  # the companion is gone: nothing may bring OFFBOARD back
        after = [m.custom_mode for t, m in gcs.since(rtl[0], "CURRENT_MODE")]
    finally:
        gcs.close()
    plant.stop()
    assert rc == 4, out[-3000:]
    assert "no control period for" in out and "process stalled?" in out
    assert "while the companion was not running: now AUTO.RTL" in out
    assert PX4_OFFBOARD not in after, "the companion's setpoints put the vehicle back into OFFBOARD"
    rows = read_truth(truth)
    t_rtl = next(float(r["t_s"]) for r in rows if r["mode"] == "AUTO.RTL")
    assert {r["mode"] for r in rows if float(r["t_s"]) >= t_rtl} == {"AUTO.RTL"}
    r = _report(tmp_path)
    assert r["stop_reason"] == "pilot_takeover"
    gaps = r["gaps"]
    assert gaps["count"] >= 1 and gaps["longest_s"] >= 2.9
    gap = max(gaps["gaps"], key=lambda g: g["duration_s"])
    assert gap["mode_after"] == "AUTO.RTL" and gap["held"]
    # the newest buffered state is judged by the plant's own stamp (time_boot_ms via TIMESYNC), so it is
    # as old as it is: fresh when the socket kept up, old when the kernel dropped the rest
    assert gap["first_state_timed_by"] == "autopilot" and 0.0 <= gap["first_state_age_s"] < gap["duration_s"]
    stop_after = t_exit - t_cont
    print(
        f"stall 3.0 s: gap {gap['duration_s']:.2f} s logged {logged - t_cont:.3f} s after SIGCONT, "
        f"failsafe RTL {rtl[0] - t_stop:.2f} s into the stall, mode {gap['mode_after']} from "
        f"{gap['mode_from']} {gap['mode_known_after_s']:.3f} s after resuming, process exit "
        f"{stop_after:.2f} s after SIGCONT, first state {gap['first_state_age_s']:.2f} s old"
    )


def test_stall_0_3s_flies_on(spawn, free_instance, tmp_path):
    plant, truth, gcs, run = _fly(spawn, free_instance, tmp_path, duration=8)
    try:
        t_stop, t_cont, logged = _stall(run, 0.3)
        rc = run.wait(timeout=40)
        out = run.output()
        modes = [m.custom_mode for t, m in gcs.since(t_stop, "CURRENT_MODE")]
    finally:
        gcs.close()
    plant.stop()
    assert rc == 0, out[-3000:]
    assert logged is not None and "no control period for 0.3" in out, out[-3000:]
    assert PX4_AUTO_RTL not in modes
    gaps = _report(tmp_path)["gaps"]
    assert gaps["count"] >= 1 and 0.25 <= gaps["longest_s"] < 0.5
    print(f"stall 0.3 s: gap {gaps['longest_s']:.2f} s logged {logged - t_cont:.3f} s after SIGCONT; flew on")
