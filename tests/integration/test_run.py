"""`offboard run` against `sitl-plant`: two real processes over loopback UDP/TCP.

Shortened flights at --speedup 2 (both processes), bounded in time. Asserted: adaptive_mod
within 1.5x of the in-process experiment, the loop's p99 inside its period (16.7 ms at 2x)
and deadline misses under 1% (with --realtime, as a companion would run)."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

from offboard.ports import free_port
from tests.conftest import CONFIG, wait_for

pytestmark = pytest.mark.integration

SPEEDUP = 2.0
PAPER = CONFIG / "scenarios" / "paper.toml"


def start_plant(spawn, inst, *extra):
    return spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--speedup",
        str(SPEEDUP),
        "--gcs-target",
        f"127.0.0.1:{free_port()}",
        *extra,
    )


def start_run(spawn, inst, *extra):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--connect-timeout",
        "20",
        "--realtime",
        *extra,
    )


def results(report_dir):
    data = json.loads((report_dir / "results.json").read_text())
    name = next(k for k in data if not k.startswith("_"))
    return name, data[name], data["_meta"]


def position_errors(csv_path):
    import csv

    import numpy as np

    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    eta = np.array([[float(r[f"eta_{a}"]) for a in "xyz"] for r in rows])
    ref = np.array([[float(r[f"eta_ref_{a}"]) for a in "xyz"] for r in rows])
    return np.linalg.norm(ref - eta, axis=1)


def in_process_rmse_after_10s(duration_s: float) -> float:
    import argparse

    from flightspec import load_scenario
    from offboard.commands.solver_option import apply_solver
    from offboard.config import load_config
    from offboard.controllers import ControllerKind
    from offboard.experiment.metrics import summarize
    from offboard.experiment.runner import RunSettings, run_closed_loop

    config = apply_solver(load_config(), argparse.Namespace(solver="rti"))
    trace = run_closed_loop(ControllerKind.ADAPTIVE_MOD, config, load_scenario(PAPER), RunSettings(duration_s))
    return summarize(trace, config.controller.mu_max)["pos_rmse_after_10s_m"]


@pytest.mark.slow
def test_two_terminal_flow_paper_adaptive_mod(spawn, free_instance, tmp_path):
    inst = free_instance()
    duration = 20.0
    plant = start_plant(spawn, inst)
    run = start_run(
        spawn,
        inst,
        "--controller",
        "adaptive_mod",
        "--scenario",
        str(PAPER),
        "--duration",
        str(duration),
        "--report",
        str(tmp_path / "report"),
    )
    rc = run.wait(timeout=90)
    out = run.output()
    assert rc == 0, out + plant.output()
    for step in ("px4", "vehicle in OFFBOARD", "armed", "at the start", "scenario done", "AUTO.LOITER"):
        assert step in out, (step, out)
    name, r, meta = results(tmp_path / "report")
    assert name == "adaptive_mod" and meta["autopilot"] == "px4" and meta["speedup"] == SPEEDUP
    assert r["steps"] == pytest.approx(duration * 30, rel=0.03)
    reference = in_process_rmse_after_10s(duration)
    print(
        f"two-process {r['pos_rmse_after_10s_m']:.3f} m vs in-process {reference:.3f} m; "
        f"loop p99 {r['loop_ms']['p99']:.2f} ms, misses {r['deadline_misses']}, "
        f"telemetry age p99 {r['telemetry_age_ms']['p99']:.1f} ms"
    )
    assert r["pos_rmse_after_10s_m"] <= 1.5 * reference
    assert r["loop_ms"]["p99"] < 1e3 / (30 * SPEEDUP)
    assert r["deadline_misses"] < 0.01 * r["steps"]
    assert r["stop_reason"] == "completed"
    assert (tmp_path / "report" / "adaptive_mod.csv").exists() and (tmp_path / "report" / "errors.png").exists()
    # the plant is still there, holding: stop it cleanly
    plant.stop()


@pytest.mark.slow
def test_ardupilot_persona_over_tcp(spawn, free_instance, tmp_path):
    inst = free_instance()
    tcp = free_port("tcp")
    plant = start_plant(spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp))
    assert wait_for(lambda: "listening" in plant.output(), 20)
    run = start_run(
        spawn,
        inst,
        "--connect",
        f"tcp:127.0.0.1:{tcp}",
        "--autopilot",
        "ardupilot",
        "--controller",
        "mod",
        "--duration",
        "6",
        "--takeoff-alt",
        "2",
        "--report",
        str(tmp_path / "report"),
        "--no-figures",
    )
    rc = run.wait(timeout=90)
    out = run.output()
    assert rc == 0, out + plant.output()
    order = [
        out.index(s)
        for s in (
            "ardupilot",
            "vehicle in GUIDED",
            "] armed",
            "takeoff to 2 m",
            "at the start",
            "scenario done",
            "holding in GUIDED at zero velocity",
        )
    ]
    assert order == sorted(order), out
    assert "LOITER" not in out  # ArduPilot's LOITER descends without a pilot's throttle
    name, r, meta = results(tmp_path / "report")
    assert meta["autopilot"] == "ardupilot" and r["steps"] > 150
    # the Table 2 reference starts 5.8 m from eta0: after 6 s the error must have shrunk markedly
    err = position_errors(tmp_path / "report" / "mod.csv")
    assert err[0] > 5.0 and err[-1] < 0.4 * err[0], (err[0], err[-1])


def _wait_line(proc, pattern, timeout):
    found = wait_for(lambda: re.search(pattern, proc.output()), timeout, interval=0.01)
    return time.monotonic() if found else None


@pytest.mark.slow
@pytest.mark.parametrize("persona", ["px4-udp", "ardupilot-tcp"])
def test_plant_killed_mid_flight(spawn, free_instance, tmp_path, persona):
    inst = free_instance()
    if persona == "px4-udp":
        plant = start_plant(spawn, inst)
        link = ()
    else:
        tcp = free_port("tcp")
        plant = start_plant(spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp))
        assert wait_for(lambda: "listening" in plant.output(), 20)
        link = ("--connect", f"tcp:127.0.0.1:{tcp}")
    run = start_run(
        spawn,
        inst,
        *link,
        "--controller",
        "nominal",
        "--duration",
        "60",
        "--report",
        str(tmp_path / "r"),
        "--no-figures",
    )
    assert _wait_line(run, "at the start", 60), run.output()
    time.sleep(1.0)
    plant.popen.kill()
    killed = time.monotonic()
    plant.popen.wait()
    warned = _wait_line(run, "telemetry stale", 5)
    assert warned is not None, run.output()
    assert (warned - killed) * SPEEDUP < 1.0, "loss reported within 1 s (simulated)"
    rc = run.wait(timeout=10)
    ended = time.monotonic()
    out = run.output()
    assert rc == 3, out
    assert "heartbeat lost" in out and "stopped commanding" in out
    assert "EOF on TCP socket" not in out
    if persona == "ardupilot-tcp":
        assert "the vehicle closed the connection" in out
    assert (ended - killed) * SPEEDUP < 3.0 + 1.5
    name, r, _ = results(tmp_path / "r")  # the report is still written
    assert r["stop_reason"] == "link_lost" and r["steps"] > 0


@pytest.mark.slow
def test_pilot_takeover_is_honoured(spawn, free_instance):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    inst = free_instance()
    start_plant(spawn, inst)
    run = start_run(spawn, inst, "--controller", "nominal", "--duration", "60")
    assert _wait_line(run, "at the start", 60), run.output()
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + inst}", source_system=255, source_component=190)
    try:
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None
        sysid = hb.get_srcSystem()  # PX4: instance + 1
        gcs.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 129, 3, 0, 0, 0, 0, 0)  # POSCTL
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == 0
        rc = run.wait(timeout=15)
        out = run.output()
        assert rc == 4, out
        assert "left OFFBOARD (now POSCTL)" in out and "stopped commanding" in out
        # the vehicle stays in the pilot's mode: the companion did not switch it back
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and hb.get_srcComponent() == 1:
                assert (hb.custom_mode >> 16) & 0xFF == 3
    finally:
        gcs.close()


@pytest.mark.slow
def test_sigterm_holds_and_writes_the_report(spawn, free_instance, tmp_path):
    inst = free_instance()
    start_plant(spawn, inst)
    run = start_run(
        spawn, inst, "--controller", "adaptive", "--duration", "60", "--report", str(tmp_path / "r"), "--no-figures"
    )
    assert _wait_line(run, "at the start", 60), run.output()
    time.sleep(1.0)
    run.popen.send_signal(signal.SIGTERM)
    rc = run.wait(timeout=15)
    out = run.output()
    assert rc == 130, out
    assert "requesting AUTO.LOITER" in out and "vehicle in AUTO.LOITER" in out
    name, r, _ = results(tmp_path / "r")
    assert r["stop_reason"] == "interrupted" and r["steps"] > 30


def test_no_vehicle_clear_message(spawn, free_instance):
    inst = free_instance()
    run = spawn("offboard.cli", "run", "--instance", str(inst), "--connect-timeout", "1")
    rc = run.wait(timeout=30)
    out = run.output()
    assert rc == 3
    assert f"no vehicle HEARTBEAT on udpin:0.0.0.0:{14540 + inst} within" in out and "heard: nothing" in out


@pytest.mark.slow
def test_restarted_plant_is_not_flown_blindly(spawn, free_instance):
    """The plant dies and a new one comes up on the same ports before the heartbeat timeout: it is a
    vehicle on the ground in another mode, so the controller stops (never re-arms or re-engages)."""
    inst = free_instance()
    gcs_port = free_port()
    plant = spawn("sitl_plant.cli", "--instance", str(inst), "--gcs-target", f"127.0.0.1:{gcs_port}")
    run = spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--solver",
        "rti",
        "--realtime",
        "--controller",
        "nominal",
        "--duration",
        "60",
        "--telemetry",
        "off",
    )
    assert _wait_line(run, "at the start", 60), run.output()
    plant.popen.kill()
    plant.popen.wait()
    again = spawn("sitl_plant.cli", "--instance", str(inst), "--gcs-target", f"127.0.0.1:{gcs_port}")
    rc = run.wait(timeout=15)
    out = run.output()
    print("restarted plant: controller exit", rc)
    assert rc in (3, 4), out
    if rc == 4:  # the new vehicle was heard in time: its mode is not OFFBOARD
        assert "left OFFBOARD" in out or "disarmed" in out
    assert out.count("] armed") == 1 and out.count("vehicle in OFFBOARD") == 1
    # ask the new vehicle itself: still disarmed, not in OFFBOARD
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + inst}", source_system=255, source_component=190)
    try:
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = None
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and hb is None:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if m is not None and m.get_srcComponent() == 1:
                hb = m
        assert hb is not None, again.output()
        assert not hb.base_mode & 128 and (hb.custom_mode >> 16) & 0xFF != 6
    finally:
        gcs.close()
