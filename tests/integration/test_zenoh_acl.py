"""Who may send commands is Zenoh's business: a router carrying config/zenoh/commands-acl.json5
delivers a goal from the listed client ("operator") to the vehicle's subscriber and drops the
same goal from an unlisted one ("viewer"), who still reads telemetry; a client without
credentials is not let in. The router is a Python session in router mode; the senders are the
real CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard.live.commands import Ack, Goal, LiveState, kind_of
from offboard.live.inbox import LiveInbox
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, open_session
from tests.conftest import wait_for
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = [pytest.mark.integration]

REPO = Path(__file__).resolve().parents[2]
ACL = REPO / "config" / "zenoh" / "commands-acl.json5"
OPERATOR = REPO / "config" / "zenoh" / "operator-client.json5"
CREDENTIALS = REPO / "config" / "zenoh" / "credentials.example.txt"
VID = "v8"


def _client_config(tmp_path: Path, user: str) -> Path:
    password = dict(line.split(":", 1) for line in CREDENTIALS.read_text().split())[user]
    path = tmp_path / f"{user}.json5"
    conf = {"mode": "client", "scouting": {"multicast": {"enabled": False}}}
    conf["transport"] = {"auth": {"usrpwd": {"user": user, "password": password}}}
    path.write_text(json.dumps(conf))
    return path


@pytest.fixture
def acl_network(tmp_path):
    """(router endpoint, vehicle inbox answering every command as accepted)."""
    ep = endpoint(free_tcp_port())
    router = open_session(
        ZenohOptions(
            mode="router",
            config_file=ACL,
            listen=(ep,),
            extra={"transport/auth/usrpwd/dictionary_file": str(CREDENTIALS)},
        )
    )
    vehicle = open_session(ZenohOptions(config_file=_client_config(tmp_path, "vehicle"), connect=(ep,)))
    inbox = LiveInbox(VID, session=vehicle).open()
    yield ep, inbox
    inbox.close()
    vehicle.close()
    router.close()


def _goto(ep: str, config: Path, *extra: str) -> tuple[subprocess.Popen, list]:
    return subprocess.Popen(
        [sys.executable, "-m", "offboard.cli", "goto", "1", "0", "-2", "--vehicle-id", VID, "--timeout", "4",
         "--zenoh-config", str(config), "--zenoh-connect", ep, *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _answer(inbox: LiveInbox, proc: subprocess.Popen, got: list) -> tuple[int, str, str]:
    """Play the flight loop until the CLI exits: accept whatever arrives."""
    deadline = time.monotonic() + 30
    while proc.poll() is None and time.monotonic() < deadline:
        for cmd in inbox.poll():
            got.append(cmd)
            inbox.ack(Ack(VID, cmd.seq, True, kind_of(cmd)))
        time.sleep(0.02)
    out, err = proc.communicate(timeout=10)
    return proc.returncode, out, err


def test_only_the_listed_client_commands(acl_network, tmp_path):
    ep, inbox = acl_network
    got: list = []
    code, out, err = _answer(inbox, _goto(ep, OPERATOR), got)
    assert code == 0, err
    assert "accepted" in out
    assert len(got) == 1 and isinstance(got[0], Goal) and got[0].north_m == 1.0

    code, out, err = _answer(inbox, _goto(ep, _client_config(tmp_path, "viewer")), got)
    assert code == 1, (out, err)
    assert "no acknowledgement" in err  # the router dropped the put
    assert len(got) == 1 and inbox.summary()["received"] == 1


def test_unlisted_client_still_reads_telemetry(acl_network, tmp_path):
    ep, inbox = acl_network
    viewer = open_session(ZenohOptions(config_file=_client_config(tmp_path, "viewer"), connect=(ep,)))
    seen = []
    viewer.declare_subscriber(f"offboard/{VID}/live/state", lambda s: seen.append(s.payload.to_bytes()))
    try:
        assert wait_for(lambda: (inbox.publish_state(LiveState.HOLDING, seq=1), seen)[1], timeout=5)
        assert json.loads(seen[0])["state"] == "holding"
    finally:
        viewer.close()


def test_no_credentials_no_session(acl_network, tmp_path):
    ep, _inbox = acl_network
    anon = tmp_path / "anon.json5"
    anon.write_text(json.dumps({"mode": "client", "scouting": {"multicast": {"enabled": False}}}))
    with pytest.raises(ZenohSetupError):
        open_session(ZenohOptions(config_file=anon, connect=(ep,))).close()
