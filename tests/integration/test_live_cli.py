"""The live-command CLI as real processes against a real Zenoh session that answers as the
flight loop will: a LiveInbox polled by a thread, validate() with a geofence and a floor,
acknowledgements and live states back. Each CLI run is bounded in time."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from flightspec.vehicle import Geofence, SafetySpec
from offboard.live.commands import Ack, Goal, Hold, Land, LiveState, Refusal, Trajectory, kind_of, validate
from offboard.live.inbox import LiveInbox
from offboard.telemetry.session import ZenohOptions, open_session
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = [pytest.mark.integration]

REPO = Path(__file__).resolve().parents[2]
VID = "v7"
SAFETY = SafetySpec(min_altitude_m=0.5, geofence=Geofence(kind="box", z_max_m=10.0, x_m=(-5, 5), y_m=(-5, 5)))


class Responder:
    """Answers commands the way `offboard run --live` does, minus the flying: accepted goals
    report `moving` then, after `travel_s`, `arrived` (unless `arrive` is False)."""

    def __init__(self, port: int, *, arrive: bool = True, travel_s: float = 0.3):
        self.session = open_session(ZenohOptions(listen=(endpoint(port),)))
        self.inbox = LiveInbox(VID, session=self.session).open()
        self.arrive, self.travel_s = arrive, travel_s
        self.got: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        pending = None  # (cmd, arrive_at)
        while not self._stop.is_set():
            for item in self.inbox.poll():
                self.got.append(item)
                if isinstance(item, Refusal):
                    continue
                refusal = validate(item, SAFETY, max_speed_m_s=2.0)
                self.inbox.ack(Ack(VID, item.seq, refusal is None, kind_of(item), refusal))
                if refusal is not None:
                    continue
                if isinstance(item, (Goal, Trajectory)):
                    self.inbox.publish_state(LiveState.MOVING, seq=item.seq, distance_m=1.0)
                    pending = (item, time.monotonic() + self.travel_s)
                elif isinstance(item, Hold):
                    self.inbox.publish_state(LiveState.HOLDING, seq=item.seq)
                elif isinstance(item, Land):
                    self.inbox.publish_state(LiveState.LANDING, seq=item.seq)
            if pending and self.arrive and time.monotonic() > pending[1]:
                self.inbox.publish_state(LiveState.ARRIVED, seq=pending[0].seq, distance_m=0.02)
                pending = None
            time.sleep(1 / 30)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.inbox.close()
        self.session.close()


@pytest.fixture
def responder():
    made = []

    def make(**kw):
        port = free_tcp_port()
        r = Responder(port, **kw)
        made.append(r)
        return r, endpoint(port)

    yield make
    for r in made:
        r.close()


def cli(*args: str, timeout_s: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "offboard.cli", *args, "--vehicle-id", VID],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_goto_accepted_and_wait_arrived(responder):
    r, ep = responder()
    t0 = time.monotonic()
    p = cli("goto", "1", "2", "-3", "--yaw", "0.5", "--speed", "1", "--wait", "--timeout", "10", "--zenoh-connect", ep)
    elapsed_s = time.monotonic() - t0
    assert p.returncode == 0, p.stderr
    assert "accepted" in p.stdout and "arrived" in p.stdout
    goal = r.got[-1]
    assert (goal.north_m, goal.east_m, goal.down_m, goal.yaw_ned_rad, goal.speed_m_s) == (1, 2, -3, 0.5, 1)
    assert f"seq {goal.seq}: arrived" in p.stdout
    assert elapsed_s < 8
    assert r.inbox.summary()["accepted"]["goal"] == 1


def test_goto_outside_fence_is_refused_exit_3(responder):
    r, ep = responder()
    p = cli("goto", "0", "9", "-3", "--zenoh-connect", ep, "--timeout", "10")
    assert p.returncode == 3, p.stderr
    assert "refused (geofence)" in p.stdout and "outside the geofence" in p.stdout
    p = cli("goto", "0", "0", "-0.2", "--zenoh-connect", ep, "--timeout", "10")
    assert p.returncode == 3 and "refused (min_altitude)" in p.stdout
    p = cli("goto", "0", "0", "-2", "--speed", "5", "--zenoh-connect", ep, "--timeout", "10")
    assert p.returncode == 3 and "refused (too_fast)" in p.stdout
    assert r.inbox.summary()["refused"]["goal"] == {"geofence": 1, "min_altitude": 1, "too_fast": 1}


def test_goto_wait_times_out_when_never_arrived(responder):
    _r, ep = responder(arrive=False)
    p = cli("goto", "1", "1", "-2", "--wait", "--timeout", "3", "--zenoh-connect", ep)
    assert p.returncode == 1
    assert "accepted" in p.stdout and "not arrived (state moving" in p.stderr


def test_no_vehicle_times_out_exit_1():
    port = free_tcp_port()
    ep = endpoint(port)
    with open_session(ZenohOptions(listen=(ep,))):  # a network with nobody subscribed to commands
        p = cli("hold", "--timeout", "2", "--zenoh-connect", ep)
    assert p.returncode == 1 and "no vehicle subscribed" in p.stderr


def test_hold_land_and_send_trajectory(responder, tmp_path):
    r, ep = responder()
    p = cli("hold", "--wait", "--zenoh-connect", ep)
    assert p.returncode == 0 and "holding" in p.stdout, p.stderr
    csv = tmp_path / "square.csv"
    csv.write_text("t_s,x_m,y_m,z_m,yaw_rad\n0,0,0,2,0\n2,1,0,2,0\n4,1,1,2.5,0\n")
    p = cli("send-trajectory", str(csv), "--wait", "--zenoh-connect", ep)
    assert p.returncode == 0 and "arrived" in p.stdout, p.stderr
    traj = r.got[-1]
    assert isinstance(traj, Trajectory) and len(traj.points) == 3
    assert (traj.points[-1].north_m, traj.points[-1].east_m, traj.points[-1].down_m) == (1, 1, -2.5)
    p = cli("land", "--wait", "--zenoh-connect", ep)
    assert p.returncode == 0 and "landing" in p.stdout, p.stderr
    assert r.inbox.summary()["accepted"] == {"goal": 0, "trajectory": 1, "hold": 1, "land": 1}


def test_bad_trajectory_file_exit_2_nothing_sent(responder, tmp_path):
    r, ep = responder()
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m,y_m,z_m,yaw_rad\n0,0,0,2,0\n0,1,0,2,0\n")
    p = cli("send-trajectory", str(bad), "--zenoh-connect", ep)
    assert p.returncode == 2 and "does not increase" in p.stderr
    assert r.got == []


def test_watch_json_carries_the_live_state(responder):
    """`offboard watch --json` as a process: steps from a real ZenohSink, the live state from the
    responder's inbox; the records carry it as `live`."""
    from offboard.telemetry.sink import StepSample
    from offboard.telemetry.zenoh_sink import ZenohSink

    r, ep = responder()
    watch = subprocess.Popen(
        [sys.executable, "-m", "offboard.cli", "watch", "--json", "--count", "5", "--vehicle", VID,
         "--timeout", "20", "--zenoh-connect", ep],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    sink = ZenohSink(VID, ZenohOptions(connect=(ep,))).open()
    try:
        zero4 = (0.0, 0.0, 0.0, 0.0)
        seq = 0
        while watch.poll() is None and seq < 600:
            r.inbox.publish_state(LiveState.MOVING, seq=42, distance_m=1.5)
            sink.publish(
                StepSample(VID, seq, seq / 30, zero4, zero4, zero4, zero4, zero4, zero4, (), 1, 1, 1, 1, "mod", "ok")
            )
            seq += 1
            time.sleep(1 / 30)
        out, err = watch.communicate(timeout=20)
    finally:
        sink.close()
    assert watch.returncode == 0, err
    records = [json.loads(line) for line in out.splitlines()]
    assert len(records) == 5
    assert records[-1]["live"]["state"] == "moving" and records[-1]["live"]["seq"] == 42
