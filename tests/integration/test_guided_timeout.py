"""A companion killed outright on ArduPilot: the vehicle stops after the vehicle file's GUID_TIMEOUT
(1 s), not Copter's default 3 s, and the next run restores the user's original value.

Real processes over real sockets: sitl-plant's ArduPilot persona (TCP link, its GCS link heard by an
independent listener), `offboard run` with `[safety] guided_timeout_s = 1.0`, SIGKILLed mid-flight.
The stop is the plant's own "GUIDED: setpoint timeout" (heard on the GCS link) and the moment its
command leaves the last setpoint in the truth log."""

from __future__ import annotations

import csv
import json
import signal
import time

import pytest

from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import Client, free_port, start_plant

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.faults]

LOWERED_S = 1.0


def _vehicle_file(tmp_path):
    path = tmp_path / "m100-guided.toml"
    path.write_text((CONFIG / "m100.toml").read_text() + f"\n[safety]\nguided_timeout_s = {LOWERED_S}\n")
    return path


def _run(spawn, tcp: int, vehicle, tmp_path, duration: str, env: dict, *extra: str):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        *extra,
        "--connect",
        f"tcp:127.0.0.1:{tcp}",
        "--autopilot",
        "ardupilot",
        "--config",
        str(vehicle),
        "--controller",
        "nominal",
        "--solver",
        "rti",
        "--duration",
        duration,
        "--takeoff-alt",
        "2",
        "--telemetry",
        "off",
        "--connect-timeout",
        "20",
        "--report",
        str(tmp_path / f"report-{duration}"),
        "--no-figures",
        env=env,
    )


def _param(gcs: Client, name: str) -> float | None:
    sysid, compid = gcs.target
    t0 = time.monotonic()
    gcs.conn.mav.param_request_read_send(sysid, compid, name.encode(), -1)
    msg = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3, since=t0)
    return None if msg is None else float(msg.param_value)


def _last_row_t(path) -> float:
    with open(path) as fh:
        return float(fh.readlines()[-1].split(",")[0])


def _hold_after(path, after_t: float) -> tuple[float, float]:
    """(plant time the last setpoint began to be held, plant time the plant gave it up), from the truth
    log's yaw-rate command: constant while the last setpoint is held, changed when the hold takes over."""
    with open(path) as fh:
        rows = [(float(r["t_s"]), r["mu_yaw"]) for r in csv.DictReader(fh) if float(r["t_s"]) >= after_t]
    i = next(k for k in range(len(rows) - 1) if rows[k][1] == rows[k + 1][1])
    j = next(k for k in range(i, len(rows)) if rows[k][1] != rows[i][1])
    return rows[i][0], rows[j][0]


def test_killed_companion_ardupilot_stops_after_the_lowered_guid_timeout(spawn, free_instance, tmp_path):
    inst, tcp, gcs_port = free_instance(), free_port("tcp"), free_port()
    env = {"OFFBOARD_LOCK_DIR": str(tmp_path / "locks")}
    truth = tmp_path / "truth.csv"
    gcs = Client(f"udpin:127.0.0.1:{gcs_port}")
    try:
        plant = start_plant(
            spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp), "--truth-log", str(truth),
            gcs_port=gcs_port,
        )  # fmt: skip
        assert wait_for(lambda: "listening" in plant.output(), 20), plant.output()
        vehicle = _vehicle_file(tmp_path)
        run = _run(spawn, tcp, vehicle, tmp_path, "30", env)
        assert wait_for(lambda: "at the start" in run.output(), 60), run.output()[-3000:]
        assert "GUID_TIMEOUT 3 s -> 1 s" in run.output()
        time.sleep(3.0)  # tracking the paper reference, moving
        t_last_row = _last_row_t(truth)
        t_kill = time.monotonic()
        run.popen.send_signal(signal.SIGKILL)
        run.popen.wait(timeout=10)
        said = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "setpoint timeout" in m.text, 6, since=t_kill)
        assert said, "the plant never gave up the last setpoint"
        stop_after_kill = next(t for t, m in gcs.since(t_kill, "STATUSTEXT") if "setpoint timeout" in m.text) - t_kill
        time.sleep(0.5)  # the truth log's rows of the hold
        t_held, t_hold = _hold_after(truth, t_last_row)
        print(
            f"GUID_TIMEOUT {LOWERED_S:g} s: stopped {stop_after_kill:.2f} s after SIGKILL (truth log: "
            f"{t_hold - t_last_row:.2f} s after the kill, {t_hold - t_held:.2f} s after the last setpoint)"
        )
        assert stop_after_kill <= LOWERED_S + 0.25, stop_after_kill  # + a period and the plant's step
        assert t_hold - t_last_row <= LOWERED_S + 0.25 and t_hold - t_held <= LOWERED_S + 0.1
        # a kill cannot restore: the vehicle keeps the lowered value, the state file keeps the original
        assert _param(gcs, "GUID_TIMEOUT") == pytest.approx(LOWERED_S)
        assert list((tmp_path / "locks").glob("*.guid_timeout.json"))
        # the killed run left only its spooled rows: `offboard report` makes its results.json
        killed = tmp_path / "report-30"
        assert not (killed / "results.json").exists() and (killed / "nominal.csv.part").is_file()
        rep = spawn("offboard.cli", "report", str(killed))
        assert rep.wait(timeout=60) == 0, rep.output()
        assert "recovered from an interrupted flight" in rep.output(), rep.output()
        results = json.loads((killed / "results.json").read_text())
        assert results["nominal"]["stop_reason"] == "interrupted" and results["nominal"]["recovered"]["rows"] > 60
        assert results["_meta"]["autopilot"] == "ardupilot" and "interrupted flight" in results["_meta"]["recovered"]
        assert (killed / "errors.png").is_file() and (killed / "nominal.csv").is_file()
        # the next run finds its predecessor's value and restores the user's original (3 s), not 1 s
        again = _run(
            spawn, tcp, vehicle, tmp_path, "2", env, "--takeover", "--max-start-distance", "100"
        )  # it is airborne, holding
        assert again.wait(timeout=120) == 0, again.output()[-3000:]
        out = again.output()
        assert "left lowered by a companion that did not finish" in out, out
        assert "GUID_TIMEOUT restored to 3 s" in out, out
        assert _param(gcs, "GUID_TIMEOUT") == pytest.approx(3.0)
        assert not list((tmp_path / "locks").glob("*.guid_timeout.json"))
        plant.stop()
    finally:
        gcs.close()


def test_ctrl_c_restores_the_original_guid_timeout(spawn, free_instance, tmp_path):
    inst, tcp, gcs_port = free_instance(), free_port("tcp"), free_port()
    env = {"OFFBOARD_LOCK_DIR": str(tmp_path / "locks")}
    gcs = Client(f"udpin:127.0.0.1:{gcs_port}")
    try:
        plant = start_plant(spawn, inst, "--autopilot", "ardupilot", "--tcp-port", str(tcp), gcs_port=gcs_port)
        assert wait_for(lambda: "listening" in plant.output(), 20), plant.output()
        run = _run(spawn, tcp, _vehicle_file(tmp_path), tmp_path, "30", env)
        assert wait_for(lambda: "at the start" in run.output(), 60), run.output()[-3000:]
        assert _param(gcs, "GUID_TIMEOUT") == pytest.approx(LOWERED_S)
        run.popen.send_signal(signal.SIGINT)
        assert run.wait(timeout=30) == 130, run.output()[-3000:]
        assert "GUID_TIMEOUT restored to 3 s" in run.output()
        assert _param(gcs, "GUID_TIMEOUT") == pytest.approx(3.0)
        assert not list((tmp_path / "locks").glob("*.guid_timeout.json"))
        plant.stop()
    finally:
        gcs.close()
