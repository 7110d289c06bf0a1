"""Persona conformance: the same probes against sitl-plant and against the real autopilot SITL.

Each probe states one measured behaviour of a real autopilot (docs/sitl_plant.md, "Personas"). It runs
against `sitl-plant` always and against the real PX4 SIH / ArduCopter SITL when OFFBOARD_PX4_SITL /
OFFBOARD_ARDUPILOT_SITL name their folders (skipped with the reason otherwise). Real PX4 instances are
taken from 0-9 (PX4 sends the offboard link of instances above 9 to one port); OFFBOARD_PX4_INSTANCES
("8-9") narrows the range for a manual run beside other users of the same machine (ArduPilot:
OFFBOARD_ARDUPILOT_INSTANCES, default 20-99).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from offboard.ports import free_port, instance_ports, port_free
from sitl_plant import px4_messages
from tests.autopilots.autopilots import _ardupilot_usable, _px4_usable, sitl_script
from tests.conftest import REPO
from tests.integration.mavclient import FRAME_BODY_NED, MASK_VEL_YAWRATE, Client, px4_mode

pytestmark = pytest.mark.integration

CMD_ARM, CMD_SET_MODE, CMD_SET_INTERVAL = 400, 176, 511
OFFBOARD, LOITER, RTL = px4_mode(6), px4_mode(4, 3), px4_mode(4, 5)
ACCEPTED, TEMPORARILY_REJECTED, DENIED, FAILED = 0, 1, 2, 4
MSG_LOCAL_POSITION_NED, MSG_ATTITUDE, MSG_HEARTBEAT = 32, 30, 0


@dataclass
class Target:
    """One vehicle under probe: its client, instance, what it is, how to stop it."""

    kind: str  # "plant" | "real"
    client: Client
    instance: int
    stop: object
    alive: object = field(default=lambda: True)


def _register_px4_messages(client: Client) -> None:
    px4_messages.register(sys.modules[type(client.conn.mav).__module__])


def _start_plant(tmp: Path, *args: str) -> subprocess.Popen:
    log = (tmp / "plant.log").open("wb")
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_plant.cli",
            "--bind",
            "127.0.0.1",
            "--no-disturbance",
            "--gcs-target",
            f"127.0.0.1:{free_port()}",
            *args,
        ],
        cwd=REPO,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def _stop_proc(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _run_start_script(args: list[str], env: dict, out_path: Path, stop) -> str:
    """A start script with its output in a file (the autopilot it leaves running holds a pipe open);
    stopped again if the start fails half-way."""
    try:
        with out_path.open("w") as fh:
            subprocess.run(args, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, timeout=150)
    except subprocess.TimeoutExpired:
        stop()
        raise
    return out_path.read_text(errors="replace")


def _real_px4_instance() -> int:
    first, _, last = os.environ.get("OFFBOARD_PX4_INSTANCES", "0-9").partition("-")
    for inst in range(int(first), int(last or first) + 1):
        if _px4_usable(inst):
            return inst
    pytest.skip("no free PX4 instance")


@pytest.fixture(scope="module", params=["plant", pytest.param("real", marks=pytest.mark.slow)])
def px4(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4")
    if request.param == "plant":
        inst = next(i for i in range(40, 250) if all(port_free(p) for p in instance_ports(i)))
        client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=1, compid=191)
        proc = _start_plant(tmp, "--instance", str(inst))
        stop = lambda: _stop_proc(proc)  # noqa: E731
    else:
        script = sitl_script("OFFBOARD_PX4_SITL", "px4-sih")
        inst = _real_px4_instance()
        client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=1, compid=191)
        env = dict(os.environ, PX4_INSTANCE=str(inst))
        stop = lambda: (
            (tmp / "run" / "px4.pid").exists()
            and subprocess.run(  # noqa: E731
                [str(script), "stop", str(tmp / "run")], env=env, timeout=30
            )
        )
        out = _run_start_script([str(script), "start", str(tmp / "run")], env, tmp / "start.out", stop)
        if "ready" not in out:
            stop()
            pytest.fail(f"px4-sih did not boot: {out[-500:]}")
    _register_px4_messages(client)
    try:
        assert client.wait_heartbeat(20) is not None, f"no heartbeat from the {request.param} PX4"
        time.sleep(1.0)
        yield Target(request.param, client, inst, stop)
    finally:
        client.close()
        stop()


def _acks(client, cmd, since, window=0.5):
    time.sleep(window)
    return [m for _, m in client.since(since, "COMMAND_ACK") if m.command == cmd]


def _rate(client, kind, t0, t1):
    return sum(1 for t, m in client.since(t0, kind) if t <= t1) / (t1 - t0)


# ---------------------------------------------------------------------------------------------- PX4


def test_px4_sysid_is_instance_plus_one(px4):
    hb = px4.client.wait_heartbeat(5)
    assert hb.get_srcSystem() == px4.instance + 1 and hb.get_srcComponent() == 1


def test_px4_offboard_accepted_disarmed_two_acks_arming_refused_with_an_event(px4):
    c = px4.client
    t0 = time.monotonic()
    c.command(CMD_SET_MODE, 1, 6, 0)
    acks = _acks(c, CMD_SET_MODE, t0)
    assert [a.result for a in acks] == [ACCEPTED, ACCEPTED], acks  # two ACKs, no stream needed
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD, 2.5, since=t0)
    assert hb is not None and hb.base_mode == 1 and hb.system_status == 0  # as PX4: 1, UNINIT
    t1 = time.monotonic()
    ack = c.command(CMD_ARM, 1)
    assert ack is not None and ack.result == TEMPORARILY_REJECTED
    time.sleep(1.0)
    assert c.since(t1, "EVENT"), "a refusal is an EVENT"
    assert not c.since(t1, "STATUSTEXT"), [m.text for _, m in c.since(t1, "STATUSTEXT")]
    c.command(CMD_SET_MODE, 1, 4, 3)  # back to AUTO.LOITER
    assert c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LOITER, 2.5, since=t1)


def test_px4_heartbeat_stays_1_hz_through_mode_changes_current_mode_at_half_hz(px4):
    c = px4.client
    t0 = time.monotonic()
    for main, sub in ((6, 0), (4, 3), (6, 0), (4, 3)):
        time.sleep(0.9)
        c.command(CMD_SET_MODE, 1, main, sub)
    time.sleep(0.9)
    span = time.monotonic() - t0
    beats = [t for t, _ in c.since(t0, "HEARTBEAT")]
    print(f"{px4.kind} PX4: {len(beats)} heartbeats in {span:.2f} s through 4 mode changes")
    assert len(beats) <= span + 1.2  # the 1 Hz grid only: no heartbeat on a change
    assert 0.25 <= _rate(c, "CURRENT_MODE", t0, time.monotonic()) <= 0.9


def test_px4_stream_set_and_rates(px4):
    c = px4.client
    t0 = time.monotonic()
    time.sleep(2.0)
    t1 = time.monotonic()
    expected = {
        "HEARTBEAT": 1,
        "SYS_STATUS": 5,
        "ATTITUDE": 100,
        "ATTITUDE_QUATERNION": 50,
        "LOCAL_POSITION_NED": 30,
        "GLOBAL_POSITION_INT": 50,
        "ODOMETRY": 30,
        "ALTITUDE": 10,
        "EXTENDED_SYS_STATE": 5,
        "TIMESYNC": 10,
        "VFR_HUD": 10,
        "HOME_POSITION": 0.5,
        "GPS_RAW_INT": 7.5,  # real PX4 SIH: 7.5
        "ESTIMATOR_STATUS": 1,
    }
    rates = {k: _rate(c, k, t0, t1) for k in expected}
    print(f"{px4.kind} PX4 rates (Hz): { ({k: round(v, 1) for k, v in rates.items()}) }")
    # real PX4 SIH runs late itself when the host is loaded (ATTITUDE well short of 100 Hz with the
    # suite's three workers beside real autopilots); the persona keeps its schedule
    tol = 0.25 if px4.kind == "real" else 0.15
    for kind, hz in expected.items():
        assert abs(rates[kind] - hz) <= tol * hz + 0.5, (kind, rates[kind])
    ack = c.command(CMD_SET_INTERVAL, MSG_HEARTBEAT, 500000)
    assert ack is not None and ack.result == FAILED  # as PX4: not negotiable
    assert c.command(CMD_SET_INTERVAL, MSG_LOCAL_POSITION_NED, 20000).result == ACCEPTED
    time.sleep(0.3)
    t2 = time.monotonic()
    time.sleep(1.5)
    hz = _rate(c, "LOCAL_POSITION_NED", t2, time.monotonic())
    c.command(CMD_SET_INTERVAL, MSG_LOCAL_POSITION_NED, 0)  # back to the default
    assert 42 < hz < 53, hz  # the 50 Hz asked for, give or take PX4's scheduling


@pytest.mark.slow
def test_px4_takeoff_spools_and_ramps_base_mode_145_rtl_on_offboard_loss(px4):
    """Arm in OFFBOARD with 1.5 m/s up: 4 m after 5.4 s (real PX4 SIH). Then the stream stops:
    RTL (no RC) switches ~1.05 s after the last setpoint, the 1 Hz heartbeat shows it 1.05-2.1 s after."""
    c = px4.client
    c.setpoint = (FRAME_BODY_NED, MASK_VEL_YAWRATE, 0.0, 0.0, -1.5, 0.0, 0.0)
    time.sleep(0.5)
    assert c.command(CMD_SET_MODE, 1, 6, 0).result == ACCEPTED
    assert c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD, 2.5)
    t_arm = time.monotonic()
    assert c.command(CMD_ARM, 1).result == ACCEPTED
    reached = c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z <= -4.0, 12, since=t_arm)
    assert reached is not None
    t_4m = next(t for t, m in c.since(t_arm, "LOCAL_POSITION_NED") if m is reached) - t_arm
    hb = c.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD and m.base_mode & 128, 2, since=t_arm
    )
    c.setpoint = None
    time.sleep(0.06)
    t_last = c.last_setpoint_sent
    rtl = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, 4, since=t_last)
    t_rtl = next(t for t, m in c.since(t_last, "HEARTBEAT") if m is rtl) - t_last if rtl else math.nan
    print(
        f"{px4.kind} PX4: 4 m after {t_4m:.2f} s from arming; base_mode {hb and hb.base_mode}; "
        f"RTL heartbeat {t_rtl:.2f} s after the last setpoint"
    )
    assert hb is not None and hb.base_mode == 145
    # the switch ~1.05 s after the last setpoint, seen in the next 1 Hz heartbeat: 1.05-2.1 s, with room
    # for the suite's three workers beside real autopilots (PX4 itself runs late at that load)
    assert 1.0 <= t_rtl <= 2.6  # RTL then flies home, lands, disarms: tests/unit/sitl_plant/test_modes.py
    if px4.kind == "real" and abs(t_4m - 5.4) > 0.6:
        pytest.xfail(
            f"real PX4 SIH reached 4 m after {t_4m:.2f} s: the profile says 5.4 s; on a loaded "
            "host real PX4 climbs later, and the persona keeps the profile's 5.4"
        )
    assert t_4m == pytest.approx(5.4, abs=0.6)


# ---------------------------------------------------------------------------------------------- ArduPilot


@pytest.fixture(scope="module", params=["plant", pytest.param("real", marks=pytest.mark.slow)])
def ardupilot(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ardupilot")
    if request.param == "plant":
        inst = next(i for i in range(40, 250) if all(port_free(p) for p in instance_ports(i)))
        client = Client(f"udpin:127.0.0.1:{14540 + inst}", sysid=255, compid=190, unused=0.0)
        proc = _start_plant(tmp, "--instance", str(inst), "--autopilot", "ardupilot", "--tcp-port", "0")
        stop, alive = (lambda: _stop_proc(proc)), (lambda: True)
    else:
        script = sitl_script("OFFBOARD_ARDUPILOT_SITL", "arducopter-sitl")
        port = free_port()
        client = Client(f"udpin:127.0.0.1:{port}", sysid=255, compid=190, unused=0.0)  # bind first
        first, _, last = os.environ.get("OFFBOARD_ARDUPILOT_INSTANCES", "20-99").partition("-")
        inst = next((i for i in range(int(first), int(last or first) + 1) if _ardupilot_usable(i)), None)
        if inst is None:
            pytest.skip("no free ArduPilot SITL instance")
        env = dict(os.environ, AP_INSTANCE=str(inst))
        pid_file = tmp / "run" / "arducopter.pid"
        stop = lambda: (
            pid_file.exists()
            and subprocess.run(  # noqa: E731
                [str(script), "stop", str(tmp / "run")], env=env, timeout=30
            )
        )
        out = _run_start_script([str(script), "start", str(tmp / "run"), str(port)], env, tmp / "start.out", stop)

        def alive():
            try:
                os.kill(int(pid_file.read_text()), 0)
                return True
            except (OSError, ValueError):
                return False

        if "started" not in out:
            stop()
            pytest.fail(f"arducopter-sitl did not start: {out[-500:]}")
    try:
        assert client.wait_heartbeat(30) is not None, f"no heartbeat from the {request.param} ArduPilot"
        yield Target(request.param, client, inst, stop, alive)
    finally:
        client.close()
        stop()


def test_ardupilot_streams_nothing_but_heartbeat_until_asked(ardupilot):
    c = ardupilot.client
    t0 = time.monotonic()
    time.sleep(2.0)
    kinds = {m.get_type() for _, m in c.since(t0)}
    print(f"{ardupilot.kind} ArduPilot, unasked: {sorted(kinds)}")
    assert "HEARTBEAT" in kinds
    assert not kinds & {"LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS"}


def test_ardupilot_streams_on_request(ardupilot):
    """Messages a just-booted ArduPilot has (no position before its EKF settles): ATTITUDE, SYS_STATUS."""
    c = ardupilot.client
    assert c.command(CMD_SET_INTERVAL, MSG_ATTITUDE, 100000).result == ACCEPTED  # zeros in unused params
    c.conn.mav.request_data_stream_send(c.target[0], c.target[1], 2, 4, 1)  # EXTENDED_STATUS at 4 Hz
    time.sleep(0.6)
    t0 = time.monotonic()
    time.sleep(2.5)
    t1 = time.monotonic()
    # ATTITUDE's rate on the autopilot's own clock (time_boot_ms): a loaded host delivers in bursts
    # (counted on arrival, a burst reads as a rate the autopilot never sent)
    stamps = [m.time_boot_ms for t, m in c.since(t0, "ATTITUDE") if t <= t1]
    att = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e3) if len(stamps) > 2 else 0.0
    sys_status = _rate(c, "SYS_STATUS", t0, t1)
    print(f"{ardupilot.kind} ArduPilot on request: ATTITUDE {att:.1f} Hz, SYS_STATUS {sys_status:.1f} Hz")
    assert 8.5 <= att <= 11.5 and 3.0 <= sys_status <= 5.0


def test_ardupilot_nan_in_a_used_param_is_refused(ardupilot):
    """Real ArduCopter SITL aborts on the floating-point trap; the persona answers DENIED + STATUSTEXT
    (what NaN-tolerant hardware does). Runs last: it may end the real SITL."""
    c = ardupilot.client
    t0 = time.monotonic()
    c.conn.mav.command_long_send(
        c.target[0], c.target[1], CMD_SET_INTERVAL, 0, MSG_ATTITUDE, 100000, math.nan, 0, 0, 0, 0
    )
    time.sleep(2.0)
    acks = [m.result for m in _acks(c, CMD_SET_INTERVAL, t0, 0.0)]
    died = not ardupilot.alive()
    texts = [m.text for _, m in c.since(t0, "STATUSTEXT")]
    print(f"{ardupilot.kind} ArduPilot, NaN param3: ACKs {acks}, texts {texts}, process ended: {died}")
    assert ACCEPTED not in acks
    if ardupilot.kind == "plant":
        assert acks == [DENIED] and any("NaN" in t for t in texts)
    else:
        assert died or acks == [DENIED]
