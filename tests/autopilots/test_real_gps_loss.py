"""GPS loss on real PX4 SIH (OFFBOARD_PX4_SITL): mid-flight, PX4's simulated GPS is told it sees no
satellites (SIM_GPS_USED 0: its GPS then reports fix 0, the EKF dead-reckons). The companion must
stop within 0.5 s of PX4's GPS_RAW_INT saying so, after asking for AUTO.LOITER, and say why; what
PX4 does afterwards (its estimator flags, its own failsafe) is watched on the same link and printed.
ArduCopter SITL (OFFBOARD_ARDUPILOT_SITL): SIM_GPS1_ENABLE 0 mid-flight, sent through a relay on its
only MAVLink port; the companion already sits in GUIDED, its hold, and streams zero velocity."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import select
import socket
import threading
import time

import pytest

from tests.autopilots.autopilots import arducopter, px4_sih  # noqa: F401  (fixtures)
from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import Client, free_port
from tests.integration.test_flight_safety import stamps

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "vehicles" / "px4-sih.toml"
PX4_MODES = {(4, 3): "AUTO.LOITER", (4, 6): "AUTO.LAND", (4, 5): "AUTO.RTL", (6, 0): "OFFBOARD", (2, 0): "ALTCTL"}


def _mode(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub), PX4_MODES.get((main, 0), f"main {main} sub {sub}"))


def test_real_px4_gps_loss_stops_within_half_a_second(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "r"
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4_sih.instance),
        "--config",
        str(VEHICLE),
        "--telemetry",
        "off",
        "--no-figures",
        "--arm",
        "--controller",
        "nominal",
        "--duration",
        "30",
        "--report",
        str(report),
    )
    try:
        assert wait_for(lambda: "flying the scenario" in run.output(), 120), run.output()[-3000:]
        time.sleep(3.0)
        px4_sih.param_set("SIM_GPS_USED", 0)
        injected = time.monotonic()
        assert wait_for(lambda: "stopping: navigation" in run.output(), 10), run.output()[-3000:]
        seen = time.monotonic()
        rc = run.wait(timeout=30)
        out = run.output()
        assert rc == 9, out[-3000:]
        line = re.search(r"stopping: navigation: PX4 reports GPS fix 0 .*\(([\d.]+) s after the report\)", out)
        assert line, out[-3000:]
        (t_stop,) = stamps(out, r"stopping: navigation")
        held = stamps(out, r"vehicle in AUTO\.LOITER")
        # after our exit, what PX4 does by itself: its mode, landed state and estimator flags
        judge = Client(px4_sih.companion_url, sysid=255, compid=190)
        try:
            judge.announce()
            for msg_id in (230, 24, 245):
                judge.conn.mav.command_long_send(px4_sih.sysid, 1, 511, 0, msg_id, 2e5, 0, 0, 0, 0, 0)
            t0 = time.monotonic()
            time.sleep(15.0)
            seen_modes, flags, landed = [], [], []
            for t, m in judge.since(t0):
                kind = m.get_type()
                if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                    name = _mode(m.custom_mode)
                    if not seen_modes or seen_modes[-1][1] != name:
                        seen_modes.append((round(t - injected, 1), name))
                elif kind == "ESTIMATOR_STATUS" and (not flags or flags[-1][1] != m.flags):
                    flags.append((round(t - injected, 1), m.flags, round(m.pos_horiz_accuracy, 1)))
                elif kind == "EXTENDED_SYS_STATE" and (not landed or landed[-1][1] != m.landed_state):
                    landed.append((round(t - injected, 1), m.landed_state))
        finally:
            judge.close()
        print(
            f"real PX4 GPS loss: our stop {float(line.group(1)):.3f} s after PX4's GPS_RAW_INT fix 0 arrived, "
            f"{seen - injected:.2f} s after SIM_GPS_USED 0 was set (polled); AUTO.LOITER shown "
            f"{(held[0] - t_stop) if held else float('nan'):.2f} s after the stop. Afterwards (s after the "
            f"injection): modes {seen_modes}, ESTIMATOR_STATUS (flags, accuracy m) {flags}, landed_state {landed}"
        )
        assert float(line.group(1)) <= 0.5
        assert "requesting AUTO.LOITER" in out[out.find("stopping: navigation") :]
        res = json.loads((report / "results.json").read_text())["nominal"]
        assert res["stop_reason"] == "navigation_lost"
    finally:
        px4_sih.param_set("SIM_GPS_USED", 10)


class _Tap:
    """A UDP relay between ArduCopter SITL's SERIAL0 (a UDP client sending to `ap_port`) and the
    companion (listening on `companion_port`), which reads what ArduPilot says and can speak to it
    as a GCS (sysid 255): SITL has one MAVLink port, which the companion holds."""

    def __init__(self, ap_port: int, companion_port: int):
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.ap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ap_sock.bind(("127.0.0.1", ap_port))
        self.co_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.co_sock.bind(("127.0.0.1", 0))
        self.companion = ("127.0.0.1", companion_port)
        self.ap_addr = None
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.seen: list[tuple[float, object]] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            ready, _, _ = select.select([self.ap_sock, self.co_sock], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                now = time.monotonic()
                if sock is self.ap_sock:
                    self.ap_addr = addr
                    with contextlib.suppress(OSError):  # the companion not listening yet
                        self.co_sock.sendto(data, self.companion)
                    for msg in self.parser.parse_buffer(data) or []:
                        self.seen.append((now, msg))
                elif self.ap_addr is not None:
                    self.ap_sock.sendto(data, self.ap_addr)

    def param_set(self, name: str, value: float) -> None:
        msg = self.gcs.param_set_encode(1, 1, name.encode(), float(value), 9)  # MAV_PARAM_TYPE_REAL32
        self.ap_sock.sendto(msg.pack(self.gcs), self.ap_addr)

    def since(self, t0: float, kind: str) -> list[tuple[float, object]]:
        return [(t, m) for t, m in list(self.seen) if t >= t0 and m.get_type() == kind]

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.ap_sock.close()
        self.co_sock.close()


AP_MODES = {0: "STABILIZE", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 17: "BRAKE", 20: "GUIDED_NOGPS"}


def test_real_ardupilot_gps_loss_stops_within_half_a_second(arducopter, spawn, tmp_path):  # noqa: F811
    companion_port = free_port()
    report = tmp_path / "r"
    run = spawn(
        "offboard.cli",
        "run",
        "--connect",
        f"udpin:127.0.0.1:{companion_port}",
        "--config",
        str(CONFIG / "vehicles" / "arducopter-sitl.toml"),
        "--controller",
        "nominal",
        "--duration",
        "30",
        "--connect-timeout",
        "30",
        "--stream-timeout",
        "120",
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *arducopter.arm_flags,
    )
    assert wait_for(lambda: "offboard run:" in run.output(), 60), run.output()
    tap = _Tap(arducopter.port, companion_port)
    try:
        arducopter.start()
        assert wait_for(lambda: "flying the scenario" in run.output(), 200), run.output()[-3000:]
        time.sleep(3.0)
        injected = time.monotonic()
        tap.param_set("SIM_GPS1_ENABLE", 0)
        assert wait_for(lambda: "stopping: navigation" in run.output(), 15, interval=0.01), (
            run.output()[-3000:] + arducopter.log()[-2000:]
        )
        seen = time.monotonic()
        rc = run.wait(timeout=30)
        out = run.output()
        time.sleep(12.0)  # what ArduPilot does by itself afterwards
        fixes = [(t, m.fix_type) for t, m in tap.since(injected - 1.0, "GPS_RAW_INT")]
        lost = [t for t, fix in fixes if t >= injected and fix < 3]
        ekf, modes = [], []
        for t, m in tap.since(injected - 1.0, "EKF_STATUS_REPORT"):
            if not ekf or ekf[-1][1] != m.flags:
                ekf.append((round(t - injected, 2), m.flags, round(m.pos_horiz_variance, 2)))
        for t, m in tap.since(injected - 1.0, "HEARTBEAT"):
            name = AP_MODES.get(m.custom_mode, str(m.custom_mode))
            if m.get_srcComponent() == 1 and (not modes or modes[-1][1] != name):
                modes.append((round(t - injected, 2), name))
        texts = [(round(t - injected, 2), m.text) for t, m in tap.since(injected, "STATUSTEXT")]
    finally:
        tap.close()
    line = re.search(r"stopping: navigation: ArduPilot .*?\(([\d.]+) s after the report\)", out)
    print(
        f"real ArduPilot GPS loss: GPS_RAW_INT fix < 3 on the wire {lost[0] - injected if lost else math.nan:.3f} s "
        f"after SIM_GPS1_ENABLE 0; our stop seen in the log {seen - lost[0] if lost else math.nan:.3f} s after "
        f"that ({line.group(1) if line else '?'} s after the report by our clock); exit {rc}. Afterwards (s after "
        f"the injection): modes {modes}, EKF_STATUS_REPORT (flags, horizontal test ratio) {ekf}, texts {texts}"
    )
    assert rc == 9, out[-3000:]
    assert line, out[-3000:]
    assert lost and seen - lost[0] <= 0.5
    assert "holding in GUIDED at zero velocity" in out[out.find("stopping: navigation") :]
    res = json.loads((report / "results.json").read_text())["nominal"]
    assert res["stop_reason"] == "navigation_lost"
