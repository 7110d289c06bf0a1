"""The fault suite: what the controller and the plant do when the link, the peers and the solver
misbehave, and that every report and recording survives. Two real processes (plus the relay,
a router or a recorder) at --speedup 2, shortened flights, bounded in time.

CI runs a representative subset; `python benchmarks/fault_grid.py` flies the full 3x3
loss x delay grid and prints the table quoted in the README."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest

from tests.conftest import wait_for
from tests.integration.faultkit import (
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    SPEEDUP,
    check_report,
    plant_counters,
    read_truth,
    safe_end,
    start_plant,
    start_relay,
    start_run,
)
from tests.integration.mavclient import Client, free_port

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

CURRENT_MODE_ID, SET_MESSAGE_INTERVAL = 436, 511


def in_process_rmse_after_10s(duration_s: float) -> float:
    """adaptive_mod on the in-process plant (no link at all): the clean yardstick."""
    import argparse

    from flightspec import load_scenario
    from offboard.commands.solver_option import apply_solver
    from offboard.config import load_config
    from offboard.controllers import ControllerKind
    from offboard.experiment.metrics import summarize
    from offboard.experiment.runner import RunSettings, run_closed_loop
    from tests.integration.faultkit import PAPER

    config = apply_solver(load_config(), argparse.Namespace(solver="rti"))
    trace = run_closed_loop(ControllerKind.ADAPTIVE_MOD, config, load_scenario(PAPER), RunSettings(duration_s))
    return summarize(trace, config.controller.mu_max)["pos_rmse_after_10s_m"]


# Both cases are impaired from the first datagram (take-off and approach included), and nothing is
# declared in the config; the companion measures the round trip with TIMESYNC while the link is set up and
# rolls its prediction over it (and judges each state at the instant it was true: half a round trip before
# it arrived). Without that, behind 2 x 150 ms the approach does not settle (the look-ahead reference
# judged as the error, the observer slowed by the link).
@pytest.mark.parametrize(
    "loss,delay_ms", [pytest.param(0.05, 50.0, id="5pct-50ms"), pytest.param(0.0, 150.0, id="150ms-measured")]
)
def test_flight_through_impaired_link(spawn, free_instance, tmp_path, loss, delay_ms):
    inst = free_instance()
    plant, truth = start_plant(spawn, inst, tmp_path)
    relay, port, stats = start_relay(spawn, inst, tmp_path, loss=loss, delay_sim_ms=delay_ms)
    duration = 20.0
    extra = ()
    if loss >= 0.2:
        # 3 heartbeats lost in a row (0.8 % per second at 20 % loss) would trip the default 3 s timeout
        extra += ("--heartbeat-timeout", "5")
    run = start_run(spawn, f"udpout:127.0.0.1:{port}", tmp_path / "r", "--telemetry", "off", *extra, duration=duration)
    rc = run.wait(timeout=120)
    out = run.output()
    assert rc == 0, out[-3000:] + plant.output()[-2000:]
    r, t, err = check_report(tmp_path / "r")
    print(f"steps {r['steps']}, deadline misses {r['deadline_misses']}, loop p99 {r['loop_ms']['p99']:.2f} ms")
    assert r["stop_reason"] == "completed" and r["steps"] >= 0.85 * duration * 30  # a loaded host skips periods
    relay.stop()
    counts = json.loads(stats.read_text())
    for direction in ("controller->plant", "plant->controller"):
        c = counts[direction]
        assert c["received"] > 300 and (loss == 0 or c["lost"] > 0.5 * loss * c["received"]), c
    clean = in_process_rmse_after_10s(duration)
    ratio = r["pos_rmse_after_10s_m"] / clean
    print(
        f"loss {loss:.0%} delay {delay_ms:g} ms: rmse>10s {r['pos_rmse_after_10s_m']:.3f} m vs clean {clean:.3f} m "
        f"(x{ratio:.2f}), max |e| after 10 s {err[t >= 10].max():.2f} m, stale steps {r['stale_steps']}"
    )
    rtt_ms = r["link"]["rtt_ms_preflight"]
    print(f"round trip measured before the flight {rtt_ms} ms (2 x {delay_ms:g} ms one way)")
    assert 2 * delay_ms <= rtt_ms <= 2 * delay_ms + 60, "TIMESYNC measures the relay's round trip"
    assert "added to the dead time" in out  # nothing declared: the measured round trip is used
    if r["deadline_miss_fraction"] <= 0.05:
        assert ratio <= 2.0, "graceful degradation: within 2x the clean figure"
    else:  # a host too loaded to keep the 30 Hz loop: the tracking figure says more about the host
        print(f"loaded host ({r['deadline_miss_fraction']:.0%} deadline misses): ratio not judged")
        assert np.all(np.isfinite(err)) and err[t >= 10].max() < 3.0  # degraded, but still tracking
    time.sleep(3.0)  # let the hold settle (6 s simulated) before judging the end state
    plant.stop()
    ok, why = safe_end(read_truth(truth))
    assert ok, why


def _gcs_with_fast_heartbeat(gcs_port, inst):
    """A GCS client whose link gets CURRENT_MODE at 20 Hz (simulated) so a mode change is timed to 50 ms
    (PX4's HEARTBEAT stays at 1 Hz and announces a change late, as on a real PX4)."""
    from tests.integration.test_personas import _register_px4_messages

    gcs = Client(f"udpin:127.0.0.1:{gcs_port}", sysid=255, compid=190)
    _register_px4_messages(gcs)
    assert gcs.wait_heartbeat(20) is not None
    gcs.conn.mav.srcSystem = 255
    ack = None
    for _ in range(3):
        t0 = time.monotonic()
        gcs.conn.mav.command_long_send(*gcs.target, SET_MESSAGE_INTERVAL, 0, CURRENT_MODE_ID, 50_000, 0, 0, 0, 0, 0)
        ack = gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == SET_MESSAGE_INTERVAL, 2, since=t0)
        if ack is not None:
            break
    assert ack is not None and ack.result == 0
    return gcs


def test_controller_killed_plant_fails_safe_within_timeout(spawn, free_instance, tmp_path):
    inst = free_instance()
    gcs_port = free_port()
    timeout_s = 1.0
    plant, truth = start_plant(
        spawn, inst, tmp_path, "--offboard-timeout", str(timeout_s), "--failsafe", "hold", gcs_port=gcs_port
    )
    gcs = _gcs_with_fast_heartbeat(gcs_port, inst)
    try:
        run = start_run(
            spawn,
            f"udpin:127.0.0.1:{14540 + inst}",
            tmp_path / "r",
            "--telemetry",
            "off",
            controller="mod",
            duration=60,
        )
        assert wait_for(lambda: "at the start" in run.output(), 60), run.output()
        time.sleep(2.0)
        assert gcs.latest("CURRENT_MODE").custom_mode == PX4_OFFBOARD
        run.popen.kill()  # SIGKILL: no goodbye, the stream just stops
        killed = time.monotonic()
        run.popen.wait()
        cm = gcs.wait(lambda m: m.get_type() == "CURRENT_MODE" and m.custom_mode == PX4_AUTO_LOITER, 10, since=killed)
        assert cm is not None
        first = min(t for t, m in gcs.since(killed, "CURRENT_MODE") if m.custom_mode == PX4_AUTO_LOITER)
        latency_sim_s = (first - killed) * SPEEDUP
        print(f"failsafe CURRENT_MODE {latency_sim_s:.3f} s (simulated) after the controller was killed")
        # the last setpoint left at most one period before the kill; 0.05 s CURRENT_MODE period on top
        assert latency_sim_s <= timeout_s + 0.2
        assert latency_sim_s >= timeout_s - 0.1, "not before the timeout either"
        assert gcs.since(killed, "EVENT"), "the failsafe is announced by a PX4 EVENT"
        time.sleep(4.0 / SPEEDUP)
    finally:
        gcs.close()
    plant.stop()
    rows = read_truth(truth)
    ok, why = safe_end(rows)
    assert ok, why
    assert not (tmp_path / "r" / "results.json").exists()  # SIGKILL: nothing half-written left behind
    assert not list((tmp_path).glob("r/*.tmp"))


def test_plant_killed_and_restarted_mid_flight(spawn, free_instance, tmp_path):
    inst = free_instance()
    plant, _ = start_plant(spawn, inst, tmp_path)
    run = start_run(
        spawn, f"udpin:127.0.0.1:{14540 + inst}", tmp_path / "r", "--telemetry", "off", controller="mod", duration=60
    )
    assert wait_for(lambda: "at the start" in run.output(), 60), run.output()
    time.sleep(1.5)
    plant.popen.kill()
    plant.popen.wait()
    time.sleep(0.3)
    plant2, truth2 = start_plant(spawn, inst, tmp_path, name="truth2")  # same ports, a fresh vehicle on the ground
    rc = run.wait(timeout=30)
    out = run.output()
    print(out[-1500:])
    # the controller must notice (stale telemetry, then a vehicle that is no longer in its flight) and stop
    assert rc in (3, 4, 5), out[-3000:]
    assert "telemetry stale" in out or "heartbeat lost" in out or "OFFBOARD" in out
    r, t, err = check_report(tmp_path / "r", "mod")
    assert r["stop_reason"] in ("link_lost", "pilot_takeover", "refused") and r["steps"] > 30
    # the restarted plant needs a moment on a loaded host: judge it on a second of its own log
    assert wait_for(lambda: truth2.exists() and len(truth2.read_text().splitlines()) > 30, 20), plant2.output()
    plant2.stop()
    rows = read_truth(truth2)
    # the restarted vehicle was never armed by the controller's leftovers: it stays on the ground
    assert all(row["armed"] == "0" for row in rows) and max(float(row["z_m"]) for row in rows) < 0.05
    assert plant_counters(plant2.log_path.read_text())["state_finite"]


def test_zenoh_router_killed_mid_flight(spawn, free_instance, tmp_path):
    from mcap.reader import make_reader

    from offboard.telemetry.recording import traces_from_recording

    inst = free_instance()
    ep = f"tcp/127.0.0.1:{free_port('tcp')}"
    router = spawn("offboard.cli", "router", "--listen", ep)
    assert wait_for(lambda: "listening" in router.output(), 20), router.output()
    mcap = tmp_path / "flight.mcap"
    rec = spawn("offboard.cli", "record", "--out", str(mcap), "--zenoh-mode", "client", "--zenoh-connect", ep)
    assert wait_for(lambda: "recording to" in rec.output(), 20), rec.output()
    plant, truth = start_plant(spawn, inst, tmp_path)
    run = start_run(
        spawn,
        f"udpin:127.0.0.1:{14540 + inst}",
        tmp_path / "r",
        "--realtime",
        "--zenoh-mode",
        "client",
        "--zenoh-connect",
        ep,
        duration=16,
    )
    assert wait_for(lambda: "at the start" in run.output(), 60), run.output()
    time.sleep(3.0)
    router.popen.kill()
    router.popen.wait()
    rc = run.wait(timeout=60)
    out = run.output()
    assert rc == 0, out[-3000:]
    r, t, err = check_report(tmp_path / "r")
    print(
        f"router killed: loop p99 {r['loop_ms']['p99']:.2f} ms, misses {r['deadline_misses']}/{r['steps']}, "
        f"telemetry {r.get('telemetry')}"
    )
    assert r["stop_reason"] == "completed"
    assert r["loop_ms"]["p99"] < 10.0 and r["deadline_misses"] < 0.01 * r["steps"]
    rec.stop(signal.SIGINT)
    with mcap.open("rb") as fh:
        summary = make_reader(fh).get_summary()  # a complete file: summary and index written
    assert summary is not None and summary.statistics.message_count > 30
    traces = traces_from_recording(mcap)
    assert traces and max(len(tr) for tr in traces.values()) > 30
    time.sleep(3.0)  # let the hold settle (6 s simulated) before judging the end state
    plant.stop()
    ok, why = safe_end(read_truth(truth))
    assert ok, why


def test_solver_forced_to_fail(spawn, free_instance, tmp_path):
    inst = free_instance()
    plant, truth = start_plant(spawn, inst, tmp_path)
    # 10 calls (0.33 s: one shifted-plan step, then zero-velocity hold) 5 s into the scenario; longer runs
    # (1 s, 3 s) and the recovery after them: tests/unit/controllers/test_solver_fault_recovery.py
    fail_from, fail_count = 150, 10
    run = start_run(
        spawn,
        f"udpin:127.0.0.1:{14540 + inst}",
        tmp_path / "r",
        "--telemetry",
        "off",
        duration=12,
        env={"OFFBOARD_TEST_SOLVER_FAIL": f"{fail_from}:{fail_count}"},
    )
    rc = run.wait(timeout=90)
    out = run.output()
    assert rc == 0, out[-3000:]
    assert "TEST FAULT INJECTION" in out
    r, t, err = check_report(tmp_path / "r")
    assert r["injected_solver_failures"] == fail_count and r["solver_failures"] >= fail_count
    window = (t >= fail_from / 30) & (t < (fail_from + fail_count) / 30 + 2.0)
    after = t >= (fail_from + fail_count) / 30 + 3.0
    print(
        f"solver failed {fail_count} calls: max |e| during + 2 s {err[window].max():.2f} m, "
        f"after recovery {err[after].max():.2f} m"
    )
    assert err[after].max() < err[window].max() + 0.5  # it recovers once the solver is back
    time.sleep(3.0)  # let the hold settle (6 s simulated) before judging the end state
    plant.stop()
    ok, why = safe_end(read_truth(truth))
    assert ok, why


def test_sigterm_mid_flight_leaves_complete_report_and_recording(spawn, free_instance, tmp_path):
    """SIGTERM to the controller (through a 5 % lossy link) and to the recorder: both finish their files."""
    from mcap.reader import make_reader

    inst = free_instance()
    ep = f"tcp/127.0.0.1:{free_port('tcp')}"
    mcap = tmp_path / "flight.mcap"
    rec = spawn("offboard.cli", "record", "--out", str(mcap), "--zenoh-listen", ep)
    assert wait_for(lambda: "recording to" in rec.output(), 20), rec.output()
    plant, truth = start_plant(spawn, inst, tmp_path)
    relay, port, stats = start_relay(spawn, inst, tmp_path, loss=0.05)
    run = start_run(spawn, f"udpout:127.0.0.1:{port}", tmp_path / "r", "--zenoh-connect", ep, duration=60)
    assert wait_for(lambda: "at the start" in run.output(), 60), run.output()
    time.sleep(3.0)
    run.popen.send_signal(signal.SIGTERM)
    rc = run.wait(timeout=30)
    assert rc == 130, run.output()[-2000:]
    r, t, err = check_report(tmp_path / "r")
    assert r["stop_reason"] == "interrupted" and r["steps"] > 60
    rec.popen.send_signal(signal.SIGTERM)
    assert rec.wait(timeout=20) == 0, rec.output()
    with mcap.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary.statistics.message_count > 60
    time.sleep(3.0)
    plant.stop()
    ok, why = safe_end(read_truth(truth))
    assert ok, why
