import json
import time

import pytest

from offboard.telemetry import session as zs
from offboard.telemetry.session import ZenohOptions, ZenohSetupError, build_config, check_endpoint, open_session
from tests.conftest import wait_for
from tests.zenoh_ports import free_tcp_port


def conf_json(conf, key):
    return json.loads(conf.get_json(key))


def test_defaults_are_peer_loopback_without_multicast(monkeypatch):
    monkeypatch.setenv(zs.RENDEZVOUS_ENV, str(free_tcp_port()))
    port = zs.rendezvous_port()
    owner = build_config(ZenohOptions(), rendezvous_owner=True)
    assert conf_json(owner, "mode") == "peer"
    assert conf_json(owner, "scouting/multicast/enabled") is False
    assert conf_json(owner, "listen/endpoints") == [f"tcp/127.0.0.1:{port}"]
    joiner = build_config(ZenohOptions(), rendezvous_owner=False)
    assert conf_json(joiner, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert conf_json(joiner, "connect/endpoints") == [f"tcp/127.0.0.1:{port}"]
    assert conf_json(joiner, "connect/retry")["period_max_ms"] <= 1000  # a late peer is found within 1 s


def test_explicit_endpoints_and_client_mode():
    c = build_config(ZenohOptions(mode="client", connect=("tcp/10.0.0.2:7447",)))
    assert conf_json(c, "mode") == "client"
    assert conf_json(c, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert conf_json(c, "listen/endpoints") == []


def test_config_file_is_used_and_flags_override(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "peer", scouting: { multicast: { enabled: false } }, // a comment\n'
        '  listen: { endpoints: ["tcp/127.0.0.1:0"] } }'
    )
    c = build_config(ZenohOptions(config_file=f, connect=("tcp/127.0.0.1:1234",)))
    assert conf_json(c, "connect/endpoints") == ["tcp/127.0.0.1:1234"]
    assert conf_json(c, "listen/endpoints") == ["tcp/127.0.0.1:0"]


@pytest.mark.parametrize(
    "bad, match",
    [
        ("127.0.0.1:7447", "PROTOCOL"),
        ("tcp/127.0.0.1", "PROTOCOL"),
        ("tcp/127.0.0.1:http", "port"),
        ("tcp/[::1]:70000", "port"),
    ],
)
def test_bad_endpoints_are_named(bad, match):
    with pytest.raises(ZenohSetupError, match=match):
        check_endpoint(bad)


def test_bad_config_file_and_mode(tmp_path):
    with pytest.raises(ZenohSetupError, match="no such file"):
        build_config(ZenohOptions(config_file=tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ZenohSetupError):
        build_config(ZenohOptions(config_file=bad))
    with pytest.raises(ZenohSetupError, match="mode"):
        build_config(ZenohOptions(mode="satellite"))


def test_bad_rendezvous_env(monkeypatch):
    monkeypatch.setenv(zs.RENDEZVOUS_ENV, "seven")
    with pytest.raises(ZenohSetupError, match=zs.RENDEZVOUS_ENV):
        zs.rendezvous_port()


def test_automatic_mode_first_owns_the_rendezvous_others_join(monkeypatch):
    """Three sessions with no flags find each other through the (test-only) rendezvous port."""
    monkeypatch.setenv(zs.RENDEZVOUS_ENV, str(free_tcp_port()))
    a = open_session(ZenohOptions())
    b = open_session(ZenohOptions())
    c = open_session(ZenohOptions())
    got = []
    try:
        sub = c.declare_subscriber("auto/**", lambda s: got.append(str(s.key_expr)))
        assert wait_for(lambda: len(c.info.peers_zid()) >= 1 and len(b.info.peers_zid()) >= 1, 5.0)
        time.sleep(0.5)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not {"auto/a", "auto/b"} <= set(got):
            a.put("auto/a", b"1"), b.put("auto/b", b"1")
            time.sleep(0.1)
        assert {"auto/a", "auto/b"} <= set(got)
        sub.undeclare()
    finally:
        for s in (c, b, a):
            s.close()
