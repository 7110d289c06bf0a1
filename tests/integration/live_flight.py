"""A live flight for the tests: `offboard run --live` as a process, the real CLI to command it,
and a Zenoh session of the test's own that hears its acknowledgements and states."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import threading
import time

import numpy as np

from tests.conftest import REPO, wait_for
from tests.zenoh_ports import endpoint, free_tcp_port

# local NED goals a few metres apart, around a start 2.5 m up
GOALS = [(2.0, 0.0, -3.0), (2.0, 2.0, -3.0), (0.0, 2.0, -2.5), (0.0, 0.0, -3.0)]


def enu(n, e, d):
    return np.array([e, n, -d])


class LiveFlight:
    """sitl-plant + `offboard run --live`, a Zenoh session of the test's own on the run's endpoint
    listening to live/ack and live/state."""

    def __init__(self, spawn, tmp_path, controller, vid, config, link_args, *extra, tolerance_m=0.1):
        """link_args: how `offboard run` reaches the vehicle (--instance/--speedup or --connect)."""
        from offboard.telemetry.session import ZenohOptions, open_session

        self.vid = vid
        self.wait_s = 40.0  # a goal's --wait
        self.tolerance_m = tolerance_m
        self.ep = endpoint(free_tcp_port())
        self.report = tmp_path / f"report-{controller}"
        self.run = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--live",
            *link_args,
            "--controller",
            controller,
            "--config",
            str(config),
            "--duration",
            "400",
            "--connect-timeout",
            "30",
            "--vehicle-id",
            vid,
            "--zenoh-listen",
            self.ep,
            "--report",
            str(self.report),
            "--no-figures",
            "--live-tolerance",
            str(tolerance_m),
            *extra,
        )
        self.session = open_session(ZenohOptions(connect=(self.ep,)))
        self.acks: list[dict] = []
        self.states: list[dict] = []
        self._lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(f"offboard/{vid}/live/ack", lambda s: self._got(self.acks, s)),
            self.session.declare_subscriber(f"offboard/{vid}/live/state", lambda s: self._got(self.states, s)),
        ]

    def _got(self, into, sample):
        with self._lock:
            into.append(json.loads(bytes(sample.payload.to_bytes())))

    def wait_live(self, timeout_s=120.0):
        assert wait_for(lambda: "live: holding at" in self.run.output(), timeout_s), self.run.output()

    def cli(self, *args, timeout_s=60.0):
        """An `offboard goto/hold/land ...` process; -> (exit code, output)."""
        p = subprocess.run(
            [sys.executable, "-m", "offboard.cli", *args, "--vehicle-id", self.vid, "--zenoh-connect", self.ep],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
        return p.returncode, p.stdout + p.stderr

    def goto(self, n, e, d, *extra, wait=True):
        args = ["goto", str(n), str(e), str(d), *extra]
        if wait:
            args += ["--wait", "--timeout", str(self.wait_s), "--tolerance", str(self.tolerance_m)]
        return self.cli(*args)

    def put(self, kind, payload: bytes):
        self.session.put(f"offboard/{self.vid}/cmd/{kind}", payload)

    def ack_for(self, seq, timeout_s=10.0):
        def find():
            with self._lock:
                return next((a for a in self.acks if a.get("seq") == seq), None)

        return wait_for(find, timeout_s)

    def state_where(self, pred, timeout_s=40.0):
        def find():
            with self._lock:
                return next((s for s in self.states if pred(s)), None)

        return wait_for(find, timeout_s)

    def close(self) -> None:
        """The test's own Zenoh session (a session left open keeps the test process alive)."""
        if self.session is None:
            return
        for sub in self._subs:
            sub.undeclare()
        self.session.close()
        self.session = None

    def finish(self, timeout_s=90):
        rc = self.run.wait(timeout=timeout_s)
        self.close()
        out = self.run.output()
        data = json.loads((self.report / "results.json").read_text())
        name = next(k for k in data if not k.startswith("_"))
        with open(self.report / f"{name}.csv") as fh:
            rows = list(csv.DictReader(fh))
        numeric = [k for k in rows[0] if k not in ("fallback",)]
        cols = {k: np.array([float(r[k]) for r in rows]) for k in numeric}
        return rc, out, data[name], cols


def trace_arrays(cols):
    t = cols["t"]
    eta = np.stack([cols[f"eta_{a}"] for a in "xyz"], axis=1)
    ref = np.stack([cols[f"eta_ref_{a}"] for a in "xyz"], axis=1)
    mu = np.stack([cols[f"mu_mu_{a}"] for a in ("x", "y", "z", "yaw")], axis=1)
    return t, eta, ref, mu


def hold_errors(cols, arrivals, targets, next_commands):
    """Per goal: the largest distance from it between 0.5 s after the arrival and the next command."""
    t, eta, _, _ = trace_arrays(cols)
    out = []
    for arr, target, t_next in zip(arrivals, targets, next_commands):
        window = (t >= arr["t_arrived_s"] + 0.5) & (t < t_next)
        assert window.sum() > 20, (arr, t_next)
        out.append(float(np.linalg.norm(eta[window] - target, axis=1).max()))
    return out


def fly_four_goals(f: LiveFlight, hold_wall_s: float):
    """The four goals in turn, each waited for with `offboard goto --wait`, then held hold_wall_s."""
    for n, e, d in GOALS:
        rc, out = f.goto(n, e, d)
        assert rc == 0, out + f.run.output()[-3000:]
        time.sleep(hold_wall_s)


def four_goal_figures(r, cols):
    live = r["live"]
    goals = [a for a in live["arrivals"] if a["kind"] == "goal"][:4]
    assert [a["seq"] for a in goals] == [s["seq"] for s in live["switches"][:4]]
    next_cmd = [s["t_s"] for s in live["switches"][1:5]]
    if len(next_cmd) < 4:  # the last goal held until the flight ended
        next_cmd.append(float(cols["t"][-1]))
    return goals, hold_errors(cols, goals, [enu(*g) for g in GOALS], next_cmd)
