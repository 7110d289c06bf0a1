"""Telemetry never goes silently nowhere: the local rendezvous survives its owner's exit (its port
in TIME-WAIT), and a flight whose telemetry no subscriber ever heard says so.

Real processes on loopback: sitl-plant, `offboard run` and `offboard watch` with no zenoh flags
(automatic mode), on a rendezvous port of the test's own ($OFFBOARD_ZENOH_RENDEZVOUS_PORT)."""

from __future__ import annotations

import json
import socket
import subprocess
import time

import pytest

from tests.conftest import CONFIG, wait_for
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

HOVER = str(CONFIG / "scenarios" / "hover.toml")


def _run(spawn, inst: int, duration: str, *args: str, env: dict | None = None):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(inst),
        "--controller",
        "nominal",
        "--scenario",
        HOVER,
        "--duration",
        duration,
        "--connect-timeout",
        "30",
        *args,
        env=env,
    )


def _plain_bind_fails(port: int) -> bool:
    """What the old owner test saw: a bind without SO_REUSEADDR refused (TIME-WAIT, or a listener)."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _time_wait_on(port: int) -> bool:
    out = subprocess.run(["ss", "-tanH", "state", "time-wait"], capture_output=True, text=True).stdout
    return any(line.split()[2].endswith(f":{port}") for line in out.splitlines() if len(line.split()) > 2)


def test_new_run_reaches_a_later_watcher_while_the_old_rendezvous_is_in_time_wait(spawn, free_instance):
    port = free_tcp_port()
    env = {"OFFBOARD_ZENOH_RENDEZVOUS_PORT": str(port)}
    # an owner of the rendezvous and a peer that joined it; the owner exits first (its side of the
    # connection, local port = the rendezvous, goes to TIME-WAIT), then the peer
    owner = spawn("offboard.cli", "watch", "--json", "--timeout", "60", env=env)
    assert wait_for(lambda: _plain_bind_fails(port) and not _time_wait_on(port), 20), owner.output()
    joiner = spawn("offboard.cli", "watch", "--json", "--timeout", "60", env=env)
    time.sleep(3.0)  # joined: a connection to the rendezvous port
    owner.stop()
    joiner.stop()
    assert wait_for(lambda: _time_wait_on(port), 5), "no TIME-WAIT on the rendezvous port"
    assert _plain_bind_fails(port)  # what made a new process believe someone owned it
    inst = free_instance()
    pl = spawn("sitl_plant.cli", "--instance", str(inst), "--scenario", HOVER)
    ctl = _run(spawn, inst, "12", env=env)
    assert wait_for(lambda: "telemetry: zenoh" in ctl.output(), 60), ctl.output()[-2000:]
    assert _time_wait_on(port)  # still within TIME-WAIT
    watch = spawn("offboard.cli", "watch", "--json", "--count", "30", "--timeout", "40", env=env)
    assert watch.wait(timeout=60) == 0, watch.output()[-2000:] + ctl.output()[-2000:]
    recs = [json.loads(line) for line in watch.output().splitlines() if line.startswith("{")]
    assert len(recs) == 30
    assert ctl.wait(timeout=90) == 0, ctl.output()[-3000:]
    summary = next(line for line in ctl.output().splitlines() if "steps published" in line)
    assert "reached a subscriber" in summary and "no subscriber" not in summary, summary
    print(f"TIME-WAIT on the rendezvous: watcher got {len(recs)} steps; run: {summary.split('telemetry: ')[1]}")
    pl.stop()


def test_run_says_when_no_subscriber_was_ever_reached(spawn, free_instance):
    inst, port = free_instance(), free_tcp_port()
    pl = spawn("sitl_plant.cli", "--instance", str(inst), "--scenario", HOVER, "--speedup", "3")
    ctl = _run(spawn, inst, "1", "--speedup", "3", "--zenoh-listen", endpoint(port))
    assert ctl.wait(timeout=90) == 0, ctl.output()[-3000:]
    out = ctl.output()
    line = next(ln for ln in out.splitlines() if "telemetry:" in ln and "steps published" in ln)
    assert "no subscriber was ever reached (published" in line and "into nothing" in line, line
    print(line)
    pl.stop()
