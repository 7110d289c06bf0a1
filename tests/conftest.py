"""Shared fixtures: free PX4-style instance numbers and managed child processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import settings

from offboard.ports import free_port, instance_ports, port_free

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"
os.environ.setdefault("MAVLINK20", "1")

# Property tests judge what is computed, not how fast: on a loaded 2-core CI machine a
# case can take 5x its quiet time, and hypothesis's 200 ms default deadline then fails it.
settings.register_profile("ci", deadline=None)
settings.load_profile("ci")


# Processes started without zenoh endpoints (e.g. `offboard run` with telemetry on by default)
# meet on a local rendezvous port: give this test session its own instead of the fixed 7447,
# so concurrent test runs neither clash nor hear each other. Children inherit os.environ.
# Each pytest-xdist worker is a session of its own: it gets its own port too.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["OFFBOARD_ZENOH_RENDEZVOUS_PORT"] = str(free_port("tcp"))
else:
    os.environ.setdefault("OFFBOARD_ZENOH_RENDEZVOUS_PORT", str(free_port("tcp")))


# the real-time flights against our own plant that inject faults or fly live input: a queue of their own
FAULT_AND_LIVE_FLIGHTS = (
    "test_faults",
    "test_link_faults",
    "test_stall",
    "test_nav_health",
    "test_guided_timeout",
    "test_telemetry_rendezvous",
    "test_live.py",
)


def _worker_group(path: str) -> str:
    """With `-n 4 --dist loadgroup` (the README's test command) the suite runs as four queues:
    the CPU-bound unit tests, the real-time flights against our own plant (tests/integration/),
    those of them that inject faults or fly live input, and the flights against real autopilot
    SITLs (tests/autopilots/, plus the persona probes, which fly both), mostly waiting on their
    boot and EKF. Within a queue tests run one at a time; the flights mostly sleep between
    periods, so three at once leave the 2 cores of CI room."""
    if "/tests/autopilots/" in path or ("/tests/integration/" in path and "test_personas" in path):
        return "autopilots"
    if "/tests/integration/" in path:
        return "faults" if any(name in path for name in FAULT_AND_LIVE_FLIGHTS) else "integration"
    return "unit"


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_worker_group(str(item.path))))


_handed_out: set[int] = set()  # ports already given to a test in this session


@pytest.fixture
def free_instance():
    """A PX4 instance number whose three UDP ports are free (distinct per call and per process)."""
    start = (os.getpid() % 180) * 5  # spread concurrent sessions; instances stay within 10..989

    def pick() -> int:
        for off in range(980):
            inst = 10 + (start + off) % 980
            ports = set(instance_ports(inst))
            if ports & _handed_out:  # 14540+I of one instance is 14580+(I-40) of another
                continue
            if all(port_free(p) for p in ports):
                _handed_out.update(ports)
                return inst
        raise RuntimeError("no free instance")

    return pick


class Proc:
    """A child process with captured output, killed at teardown."""

    def __init__(self, args: list[str], cwd: Path, env: dict, log: Path):
        self.args = args
        self.log_path = log
        self._log = log.open("wb")
        self.popen = subprocess.Popen(args, cwd=cwd, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, sig=None) -> None:
        if self.popen.poll() is None:
            self.popen.terminate() if sig is None else self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._log.close()


@pytest.fixture
def spawn(tmp_path):
    """spawn("sitl_plant.cli", "--instance", "3") -> Proc running `python -m <module> args`."""
    procs: list[Proc] = []
    counter = iter(range(1000))

    def _spawn(module: str, *args: str, env: dict | None = None) -> Proc:
        full_env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        full_env.update(env or {})
        log = tmp_path / f"{module.replace('.', '_')}-{next(counter)}.log"
        proc = Proc([sys.executable, "-m", module, *args], REPO, full_env, log)
        procs.append(proc)
        return proc

    yield _spawn
    for p in procs:
        p.stop()


def wait_for(predicate, timeout: float, interval: float = 0.05):
    """Poll predicate() until truthy or timeout; returns its last value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(interval)
        value = predicate()
    return value
