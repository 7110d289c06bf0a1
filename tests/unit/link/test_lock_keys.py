"""Link locks are keyed by what they protect: the endpoint (kind, host, port) in its network namespace."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from offboard.link.session import LinkConflict
from offboard.link.setup import LinkLock, netns_tag, url_lock_key
from tests.conftest import REPO


def test_key_names_the_network_namespace():
    ns = netns_tag()
    assert ns == f"net{os.stat('/proc/self/ns/net').st_ino}-"
    assert url_lock_key("udpin:0.0.0.0:14540").startswith(ns)
    assert url_lock_key("udpout:127.0.0.1:14580").startswith(ns)
    assert url_lock_key("serial:/dev/ttyACM0:921600").startswith("serial-")  # a device is machine-wide


def test_links_to_different_hosts_on_one_port_do_not_block_each_other(tmp_path):
    a, b = LinkLock(tmp_path), LinkLock(tmp_path)
    a.claim_url("udpout:127.0.0.2:14580")
    b.claim_url("udpout:127.0.0.3:14580")  # another vehicle, same port
    a.claim_url("tcp:127.0.0.2:5760")
    b.claim_url("tcp:127.0.0.3:5760")
    with pytest.raises(LinkConflict):
        LinkLock(tmp_path).claim_url("udpout:127.0.0.2:14580")
    with pytest.raises(LinkConflict):  # the same port, but the same host too (a name for it)
        LinkLock(tmp_path).claim_url("tcp:127.0.0.2:5760")
    a.release(), b.release()


def test_listeners_conflict_only_where_their_addresses_overlap(tmp_path):
    one, two = LinkLock(tmp_path), LinkLock(tmp_path)
    one.claim_url("udpin:127.0.0.2:14540")
    two.claim_url("udpin:127.0.0.3:14540")  # another local address: its own datagrams
    with pytest.raises(LinkConflict):  # every address: it would take theirs
        LinkLock(tmp_path).claim_url("udpin:0.0.0.0:14540")
    with pytest.raises(LinkConflict):
        LinkLock(tmp_path).claim_url("udpin:127.0.0.2:14540")
    one.release(), two.release()
    wild = LinkLock(tmp_path)
    wild.claim_url("udpin:0.0.0.0:14540")  # free once they are gone
    with pytest.raises(LinkConflict):
        LinkLock(tmp_path).claim_url("udpin:127.0.0.2:14540")
    wild.release()


def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _unshare_works(), reason="needs `unshare -n` (root or user namespaces)")
def test_two_flights_in_separate_network_namespaces_do_not_block_each_other(tmp_path):
    """Two processes, each in its own `unshare -n` namespace, hold the same URL's lock at once."""
    code = (
        "import sys, time; from pathlib import Path; from offboard.link.setup import LinkLock; "
        f"lock = LinkLock(Path({str(tmp_path)!r})); lock.claim_url('udpin:0.0.0.0:14540'); "
        "print('held', lock.keys[0], flush=True); time.sleep(30)"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = [
        subprocess.Popen(
            ["unshare", "-n", sys.executable, "-c", code],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
        )
        for _ in range(2)
    ]
    try:
        lines = [p.stdout.readline().split() for p in procs]
        assert [w[:1] for w in lines] == [["held"], ["held"]], [p.stderr.read() for p in procs if p.poll()]
        assert lines[0][1] != lines[1][1]  # keyed by each namespace
    finally:
        for p in procs:
            p.kill()
            p.wait()
