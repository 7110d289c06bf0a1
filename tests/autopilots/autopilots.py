"""Real autopilots for integration tests: PX4 SIH and ArduCopter SITL, booted per test module.

The builds are not part of the project. Tests find them through two environment variables,
and skip with the reason when they are unset (a user without them still gets a green suite):

    OFFBOARD_PX4_SITL        folder holding the `px4-sih` start/stop script (PX4 SITL, SIH quadrotor)
    OFFBOARD_ARDUPILOT_SITL  folder holding the `arducopter-sitl` script (ArduCopter SITL, "quad" physics)

`.ci/run` sets both when the builds sit beside the repository. Each boot takes a free instance
number (ports checked, a lock file held so two test sessions never share one), runs in a temporary
folder and is always stopped. Use from a test module:

    from tests.autopilots.autopilots import px4_sih, arducopter   # noqa: F401  (module fixtures)

    def test_x(px4_sih):  px4_sih.companion_url, px4_sih.sysid, px4_sih.param_set("COM_OF_LOSS_T", 1)
    def test_y(arducopter): arducopter.start() after the companion listens on arducopter.port
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import socket
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from offboard.ports import free_port, instance_ports, port_free

ENV_PX4 = "OFFBOARD_PX4_SITL"
ENV_ARDUPILOT = "OFFBOARD_ARDUPILOT_SITL"
PX4_BOOT_TIMEOUT_S = 120.0
LOCK_DIR = Path(tempfile.gettempdir()) / "offboard-autopilot-locks"


def sitl_script(env: str, name: str) -> Path:
    """The start/stop script `name` in the folder the environment variable names, or skip."""
    folder = os.environ.get(env)
    if not folder:
        pytest.skip(f"{env} is not set: point it at the {name} folder to fly the real autopilot")
    script = Path(folder).expanduser().resolve() / name
    if not (script.is_file() and os.access(script, os.X_OK)):
        pytest.skip(f"{env}={folder}: no executable {name} script there")
    return script


class _InstanceLock:
    """An exclusive lock on one instance number, across processes (released on close)."""

    def __init__(self, kind: str, instance: int):
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        self.path = LOCK_DIR / f"{kind}-{instance}.lock"
        self._fh = self.path.open("w")
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._fh.close()
            raise

    def close(self) -> None:
        self._fh.close()


def _claim(kind: str, candidates, usable) -> tuple[int, _InstanceLock]:
    for inst in candidates:
        if not usable(inst):
            continue
        try:
            lock = _InstanceLock(kind, inst)
        except OSError:
            continue
        if usable(inst):  # still free now that we hold the lock
            return inst, lock
        lock.close()
    raise RuntimeError(f"no free {kind} instance")


def _console_live(path: Path) -> bool:
    """A PX4 console socket a running PX4 answers on (a stopped PX4 leaves the file behind)."""
    if not path.exists():
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(str(path))
        except OSError:
            return False
    return True


def _px4_usable(inst: int) -> bool:
    # PX4 binds 14580+I and 18570+I and sends to 14540+I; its console server is /tmp/px4-sock-I
    return all(port_free(p) for p in instance_ports(inst)) and not _console_live(
        Path(tempfile.gettempdir(), f"px4-sock-{inst}")
    )


def _ardupilot_usable(inst: int) -> bool:
    # SITL instance I listens for RC input on UDP 5501+10I and would serve TCP 5760+10I
    return port_free(5501 + 10 * inst) and port_free(5760 + 10 * inst, "tcp")


def _run_script(args: list[str], env: dict, timeout: float, out_path: Path) -> tuple[int, str]:
    """Run a start script with its output in a file: the autopilot it leaves running in the
    background would hold a pipe open, and a captured run would wait for it to end."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with out_path.open("w") as fh:
        rc = subprocess.run(
            args, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, timeout=timeout
        ).returncode
    return rc, out_path.read_text(errors="replace")


@dataclass
class Px4Sitl:
    """A PX4 SIH instance: booted by start(), its offboard link at 14580+I -> 14540+I, sysid I+1."""

    script: Path
    run_dir: Path
    instance: int
    params: dict = field(default_factory=dict)  # set over the console after boot
    _lock: _InstanceLock | None = None

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def arm_flags(self) -> tuple[str, ...]:
        return ("--arm",)  # the opt-in: offboard run never arms without it

    @property
    def companion_port(self) -> int:
        return 14540 + self.instance

    @property
    def companion_url(self) -> str:
        return f"udpin:127.0.0.1:{self.companion_port}"

    def _env(self) -> dict:
        env = dict(os.environ, PX4_INSTANCE=str(self.instance))
        if self.params:
            env["PX4_PARAMS"] = ";".join(f"{k} {v}" for k, v in self.params.items())
        return env

    def start(self) -> None:
        rc, out = _run_script(
            [str(self.script), "start", str(self.run_dir)],
            self._env(),
            PX4_BOOT_TIMEOUT_S,
            self.run_dir.parent / f"{self.run_dir.name}-start.out",
        )
        if rc != 0 or "ready" not in out:
            raise RuntimeError(f"px4-sih did not boot (instance {self.instance}):\n{out}")

    def param_set(self, name: str, value) -> None:
        subprocess.run(
            [str(self.script), "cmd", str(self.run_dir), "param", "set", name, str(value)],
            env=self._env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=20,
            check=True,
        )

    def log(self) -> str:
        path = self.run_dir / "px4.log"
        return path.read_text(errors="replace") if path.is_file() else ""

    def stop(self) -> None:
        if (self.run_dir / "px4.pid").is_file():
            subprocess.run(
                [str(self.script), "stop", str(self.run_dir)],
                env=self._env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                timeout=30,
            )
        if self._lock is not None:
            self._lock.close()
            self._lock = None


@dataclass
class ArduPilotSitl:
    """An ArduCopter SITL instance whose SERIAL0 sends MAVLink to UDP 127.0.0.1:port.

    Bind the companion's listener on `port` before start(): datagrams refused by a closed port
    make ArduPilot's UDP client stop sending."""

    script: Path
    run_dir: Path
    instance: int
    port: int
    params: dict = field(default_factory=dict)  # written to a parm file loaded over the defaults
    speedup: float = 1.0
    _lock: _InstanceLock | None = None
    tcp: bool = False  # SERIAL0 as a TCP server on 5760+10I instead of a UDP client to `port`

    sysid = 1  # ArduPilot's default SYSID_THISMAV

    @property
    def arm_flags(self) -> tuple[str, ...]:
        return ("--arm",)  # the opt-in: offboard run never arms without it

    @property
    def companion_url(self) -> str:
        return f"tcp:127.0.0.1:{5760 + 10 * self.instance}" if self.tcp else f"udpin:127.0.0.1:{self.port}"

    def start(self) -> None:
        extra = []
        if self.params:
            parm = self.run_dir.parent / f"{self.run_dir.name}-extra.parm"
            parm.write_text("".join(f"{k} {v}\n" for k, v in self.params.items()))
            extra = [str(parm)]
        env = dict(os.environ, AP_INSTANCE=str(self.instance))
        if self.tcp:
            env["SERIAL0"] = "tcp:0"
        if self.speedup != 1.0:
            env["AP_SPEEDUP"] = f"{self.speedup:g}"
        rc, out = _run_script(
            [str(self.script), "start", str(self.run_dir), str(self.port), *extra],
            env,
            30,
            self.run_dir.parent / f"{self.run_dir.name}-start.out",
        )
        if rc != 0 or "started" not in out:
            raise RuntimeError(f"arducopter-sitl did not start (instance {self.instance}):\n{out}")

    def running(self) -> bool:
        pid_file = self.run_dir / "arducopter.pid"
        if not pid_file.is_file():
            return False
        try:
            os.kill(int(pid_file.read_text()), 0)
        except (OSError, ValueError):
            return False
        return True

    def log(self) -> str:
        path = self.run_dir / "sitl.out"
        return path.read_text(errors="replace") if path.is_file() else ""

    def stop(self) -> None:
        if (self.run_dir / "arducopter.pid").is_file():
            subprocess.run(
                [str(self.script), "stop", str(self.run_dir)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                timeout=30,
            )
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def claim_px4(run_root: Path, params: dict | None = None, first: int = 0, last: int = 10) -> Px4Sitl:
    """A Px4Sitl on a free instance (not booted yet); stop() releases the instance. PX4 instances
    above 9 all send their offboard link to 14549 (PX4's px4-rc.mavlink), so only 0-9 are usable."""
    script = sitl_script(ENV_PX4, "px4-sih")
    inst, lock = _claim("px4", range(first, last), _px4_usable)
    return Px4Sitl(script, run_root / f"px4-{inst}", inst, dict(params or {}), lock)


def claim_ardupilot(
    run_root: Path, params: dict | None = None, speedup: float = 1.0, first: int = 20, last: int = 100
) -> ArduPilotSitl:
    """An ArduPilotSitl on a free instance and companion port (not started yet)."""
    script = sitl_script(ENV_ARDUPILOT, "arducopter-sitl")
    inst, lock = _claim("ardupilot", range(first, last), _ardupilot_usable)
    return ArduPilotSitl(script, run_root / f"arducopter-{inst}", inst, free_port(), dict(params or {}), speedup, lock)


def check_flight(report: Path, controller: str, duration_s: float, rmse_max_m: float, label: str, mu_max) -> dict:
    """The checks every real-autopilot flight test makes on `offboard run --report`; -> its results."""
    r = json.loads((report / "results.json").read_text())[controller]
    with (report / f"{controller}.csv").open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    t = np.array([float(row["t"]) for row in rows])
    mu = np.array([[float(row[f"mu_mu_{a}"]) for a in "xyz"] for row in rows])
    # after 10 s, as the rmse: the paper's start is 5 m below its reference, closed at the z bound
    at_bound = np.mean(np.abs(mu[t >= 10.0]) >= np.asarray(mu_max[:3]) * (1 - 1e-6), axis=0)
    print(
        f"{label}: rmse after 10 s {r['pos_rmse_after_10s_m']:.3f} m, at bound {r['chatter']['at_bound_fraction']} "
        f"(after 10 s: {at_bound.round(3).tolist()}), loop p99 {r['loop_ms']['p99']:.1f} ms, guard {r['guard']}"
    )
    # the whole scenario was flown (on a loaded host deadline misses drop periods, not scenario time)
    assert t[-1] >= duration_s - 0.5 and r["steps"] >= 0.3 * duration_s * 30
    assert r["solver_failures"] == 0
    assert r["pos_rmse_after_10s_m"] < rmse_max_m
    assert at_bound.max() <= 0.05  # x, y, z
    assert r["guard"]["longest_cycle_s"] <= 5.0  # never cycling for long
    return r


@pytest.fixture(scope="module")
def px4_sih(tmp_path_factory):
    """A booted PX4 SIH for the whole test module (PX4 defaults), stopped at the end."""
    sitl = claim_px4(tmp_path_factory.mktemp("px4"))
    try:
        sitl.start()
        yield sitl
    finally:
        sitl.stop()


@pytest.fixture
def arducopter(tmp_path_factory):
    """An ArduCopter SITL claimed for one test, NOT started (the companion must listen first):
    call `arducopter.start()` once the companion's socket is bound. Always stopped."""
    sitl = claim_ardupilot(tmp_path_factory.mktemp("arducopter"))
    try:
        yield sitl
    finally:
        sitl.stop()
