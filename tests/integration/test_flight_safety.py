"""The flight safety rules over real UDP: `offboard run` against `sitl-plant` (two processes, --speedup 2).

No --arm -> nothing touched; an armed vehicle without --takeover -> refused, untouched; a start 50 m
away -> refused; a command leaving the geofence -> hold; an exception inside the stack -> hold
confirmed from the heartbeat within 0.5 s, report written, exit 8; telemetry stopped while
heartbeats go on (a relay here drops LOCAL_POSITION_NED and ATTITUDE) -> hold after the stale limit.
Each vehicle's truth log is the judge of what the vehicle did."""

from __future__ import annotations

import json
import re
import socket
import threading
import time

import numpy as np
import pytest

from tests.conftest import CONFIG, wait_for
from tests.integration.faultkit import read_truth
from tests.integration.mavclient import Client, free_port
from tests.integration.test_run import PAPER, SPEEDUP

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MSG_ATTITUDE, MSG_LOCAL_POSITION_NED = 30, 32


def plant(spawn, inst, tmp_path, *extra, name="truth"):
    truth = tmp_path / f"{name}.csv"
    proc = spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--bind",
        "127.0.0.1",
        "--speedup",
        str(SPEEDUP),
        "--gcs-target",
        f"127.0.0.1:{free_port()}",
        "--truth-log",
        str(truth),
        *extra,
    )
    return proc, truth


def run(spawn, *args, env=None):
    return spawn(
        "offboard.cli",
        "run",
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--telemetry",
        "off",
        "--connect-timeout",
        "20",
        "--no-figures",
        *args,
        env=env,
    )


def stamps(out: str, pattern: str) -> list[float]:
    """Clock times ([   t] prefix, simulated seconds) of the lines matching `pattern`."""
    return [float(m.group(1)) for m in re.finditer(r"^\[\s*([\d.]+)\] .*" + pattern, out, re.M)]


def untouched(rows, armed: str) -> None:
    """From the moment the companion could have acted on: one mode, one arming state, no motion."""
    if armed == "1":
        rows = rows[next(i for i, r in enumerate(rows) if r["armed"] == "1") :]
    assert len({r["mode"] for r in rows}) == 1 and {r["armed"] for r in rows} == {armed}
    pos = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])
    assert np.abs(pos).max() < 0.01, "the vehicle never moved"


def test_refusals_leave_the_vehicle_untouched(spawn, free_instance, tmp_path):
    """Three refusals at once (three vehicles): no --arm, armed without --takeover, start 50 m away."""
    far = tmp_path / "far.toml"
    far.write_text(
        'name = "far"\nduration_s = 10.0\n[initial]\neta = [50.0, 0.0, 5.0, 0.0]\n'
        '[reference]\nkind = "hover"\nposition_m = [50.0, 0.0, 5.0]\nyaw_rad = 0.0\n'
    )
    insts = [free_instance() for _ in range(3)]
    plants = [plant(spawn, i, tmp_path, name=f"truth{i}") for i in insts]
    gcs = Client(f"udpout:127.0.0.1:{18570 + insts[1]}", sysid=255, compid=190)
    try:
        assert wait_for(lambda: "listening" in plants[1][0].output(), 20)
        assert gcs.announce(10) is not None
        ack = gcs.command(400, 1.0)  # someone else arms vehicle 2 (on the ground)
        assert ack is not None and ack.result == 0
    finally:
        gcs.close()
    runs = [
        run(spawn, "--instance", str(insts[0])),
        run(spawn, "--instance", str(insts[1]), "--arm"),
        run(spawn, "--instance", str(insts[2]), "--arm", "--scenario", str(far)),
    ]
    outs = []
    for r in runs:
        rc = r.wait(timeout=60)
        outs.append(r.output())
        assert rc == 6, outs[-1]
    assert "--arm was not given" in outs[0]
    assert "already armed in" in outs[1] and "--takeover" in outs[1]
    assert re.search(r"starts 50\.2 m from the vehicle", outs[2]) and "--max-start-distance 10" in outs[2]
    time.sleep(1.0)
    for (_proc, truth), armed in zip(plants, ("0", "1", "0")):
        rows = read_truth(truth)
        assert float(rows[-1]["t_s"]) > 4.0
        untouched(rows, armed)


def test_geofence_breach_ends_in_a_hold(spawn, free_instance, tmp_path):
    inst = free_instance()
    config = tmp_path / "fenced.toml"
    config.write_text(
        (CONFIG / "m100.toml").read_text() + '\n[safety.geofence]\nkind = "cylinder"\n'
        "center_m = [0.0, 0.0]\nradius_m = 4.0\nz_max_m = 20.0\n"
    )
    proc, truth = plant(spawn, inst, tmp_path, "--no-disturbance")  # the hold, not the plant's PI loop, is judged
    r = run(
        spawn,
        "--instance",
        str(inst),
        "--arm",
        "--config",
        str(config),
        "--controller",
        "nominal",
        "--scenario",
        str(PAPER),
        "--duration",
        "40",
        "--report",
        str(tmp_path / "r"),
    )
    rc = r.wait(timeout=90)
    out = r.output()
    assert rc == 7, out
    assert "geofence" in out and "would take the vehicle" in out and "vehicle in AUTO.LOITER" in out
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert data["nominal"]["stop_reason"] == "safety_stop"
    time.sleep(2.0)  # 4 s simulated of holding
    rows = read_truth(truth)
    last_offboard = max(i for i, row in enumerate(rows) if row["mode"] == "OFFBOARD")
    t_hold = float(rows[last_offboard + 1]["t_s"])
    after = np.array([[float(row["x_m"]), float(row["y_m"])] for row in rows if float(row["t_s"]) >= t_hold])
    # the paper's reference runs to x = 7 m; the vehicle stops inside the 4 m fence (1.5 s look-ahead)
    r_max = np.hypot(after[:, 0], after[:, 1]).max()
    print(f"fence radius 4 m: farthest {r_max:.2f} m from the centre while holding")
    assert r_max < 4.0, r_max
    assert {row["mode"] for row in rows if float(row["t_s"]) >= t_hold} == {"AUTO.LOITER"}


def test_exception_in_the_stack_holds_within_half_a_second(spawn, free_instance, tmp_path):
    inst = free_instance()
    proc, truth = plant(spawn, inst, tmp_path)
    r = run(
        spawn,
        "--instance",
        str(inst),
        "--arm",
        "--controller",
        "adaptive_mod",
        "--scenario",
        str(PAPER),
        "--duration",
        "30",
        "--report",
        str(tmp_path / "r"),
        env={"OFFBOARD_TEST_RAISE": "60"},
    )
    rc = r.wait(timeout=90)
    out = r.output()
    assert rc == 8, out
    assert "TEST FAULT INJECTION" in out and "Traceback" in out and "InjectedFault" in out
    (t_err,) = stamps(out, r"error: InjectedFault")
    (t_held,) = stamps(out, r"vehicle in AUTO\.LOITER")  # confirmed by the vehicle's heartbeat
    print(f"error -> hold shown by the heartbeat: {t_held - t_err:.3f} s (simulated)")
    assert t_held - t_err <= 0.5
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    res = data["adaptive_mod"]
    assert res["stop_reason"] == "internal_error" and "InjectedFault" in res["stop_message"]
    assert res["steps"] == 60  # every row before the fault is in the report
    rows = read_truth(truth)
    assert rows[-1]["mode"] == "AUTO.LOITER" and rows[-1]["armed"] == "1"


class TelemetryCut:
    """A UDP relay between `offboard run` and the plant that, once `cut` is set, drops the
    LOCAL_POSITION_NED and ATTITUDE frames (everything else, heartbeats included, goes through)."""

    def __init__(self, plant_port: int):
        self.plant = ("127.0.0.1", plant_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.peer = None
        self.cut = False
        self.dropped = 0
        self._stop = False
        self._threads = [
            threading.Thread(target=self._up, daemon=True),
            threading.Thread(target=self._down, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _up(self):
        self.front.settimeout(0.1)
        while not self._stop:
            try:
                data, self.peer = self.front.recvfrom(4096)
            except TimeoutError:
                continue
            self.back.sendto(data, self.plant)

    def _down(self):
        self.back.settimeout(0.1)
        while not self._stop:
            try:
                data, _ = self.back.recvfrom(4096)
            except TimeoutError:
                continue
            if self.cut:
                data = self._filter(data)
            if data and self.peer is not None:
                self.front.sendto(data, self.peer)

    def _filter(self, data: bytes) -> bytes:
        keep, i = b"", 0
        while i < len(data):
            if data[i] == 0xFD and i + 10 <= len(data):  # MAVLink 2
                n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
                msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            elif data[i] == 0xFE and i + 6 <= len(data):  # MAVLink 1
                n, msg_id = 8 + data[i + 1], data[i + 5]
            else:
                return keep + data[i:]
            if msg_id in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED):
                self.dropped += 1
            else:
                keep += data[i : i + n]
            i += n
        return keep

    def close(self):
        self._stop = True
        for t in self._threads:
            t.join(timeout=1)
        self.front.close()
        self.back.close()


def test_telemetry_stopped_with_heartbeats_alive_holds_after_the_stale_limit(spawn, free_instance, tmp_path):
    inst = free_instance()
    proc, truth = plant(spawn, inst, tmp_path)
    relay = TelemetryCut(14580 + inst)
    try:
        r = run(
            spawn,
            "--connect",
            f"udpout:127.0.0.1:{relay.port}",
            "--arm",
            "--controller",
            "nominal",
            "--scenario",
            str(PAPER),
            "--duration",
            "30",
            "--stale-limit",
            "2",
        )
        assert wait_for(lambda: "at the start" in r.output() or r.popen.poll() is not None, 60), r.output()
        time.sleep(1.0)
        relay.cut = True
        rc = r.wait(timeout=30)
        out = r.output()
    finally:
        relay.close()
    assert rc == 7, out
    assert relay.dropped > 50
    (t_stale,) = stamps(out, r"warning: telemetry stale")
    (t_stop,) = stamps(out, r"stopping: telemetry stale")
    assert "heartbeats still arrive" in out and "vehicle in AUTO.LOITER" in out
    # stale noticed 0.3 s after the cut; the limit (2 s) counts from then; the 1 Hz heartbeat is alive
    assert 1.95 <= t_stop - t_stale <= 2.5, (t_stale, t_stop)  # log times are rounded to 10 ms
    assert "heartbeat lost" not in out
    rows = read_truth(truth)
    assert rows[-1]["mode"] == "AUTO.LOITER" and rows[-1]["armed"] == "1"
