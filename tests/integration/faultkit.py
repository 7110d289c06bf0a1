"""Helpers of the fault suite: processes wired through the relay, and checks that every
artefact a fault leaves behind (results.json, CSV, MCAP, truth log) is complete and readable."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from tests.conftest import CONFIG, wait_for
from tests.integration.mavclient import free_port

SPEEDUP = 2.0
PAPER = CONFIG / "scenarios" / "paper.toml"
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
PX4_OFFBOARD = 6 << 16


def start_plant(spawn, inst, tmp_path, *extra, gcs_port=None, name="truth"):
    truth = tmp_path / f"{name}.csv"
    proc = spawn(
        "sitl_plant.cli",
        "--instance",
        str(inst),
        "--bind",
        "127.0.0.1",
        "--speedup",
        str(SPEEDUP),
        "--gcs-target",
        f"127.0.0.1:{gcs_port or free_port()}",
        "--truth-log",
        str(truth),
        *extra,
    )
    return proc, truth


def start_relay(spawn, inst, tmp_path, loss=0.0, delay_sim_ms=0.0, seed=1, *extra, paused=False):
    """`offboard impair` in front of the plant's offboard link. Delays are given in simulated
    milliseconds and divided by SPEEDUP, so the controller meets the delay the figure names."""
    port = free_port()
    stats = tmp_path / f"impair-{port}.json"
    proc = spawn(
        "offboard.cli",
        "impair",
        "--listen",
        f"127.0.0.1:{port}",
        "--forward",
        f"127.0.0.1:{14580 + inst}",
        "--loss",
        str(loss),
        "--delay",
        str(delay_sim_ms / SPEEDUP),
        "--seed",
        str(seed),
        "--stats",
        str(stats),
        *(("--start-paused",) if paused else ()),
        *extra,
    )
    assert wait_for(lambda: "impair:" in proc.output(), 20), proc.output()
    return proc, port, stats


def start_run(spawn, url, report, *extra, controller="adaptive_mod", duration=20.0, env=None):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--connect",
        url,
        "--speedup",
        str(SPEEDUP),
        "--solver",
        "rti",
        "--controller",
        controller,
        "--scenario",
        str(PAPER),
        "--duration",
        str(duration),
        "--connect-timeout",
        "20",
        "--report",
        str(report),
        "--no-figures",
        *extra,
        env=env,
    )


def check_report(report: Path, controller: str = "adaptive_mod") -> tuple[dict, np.ndarray, np.ndarray]:
    """results.json parses, names the controller and the stop reason; the CSV has one complete row per
    step. Returns (result, t_s, position error norm per step)."""
    data = json.loads((report / "results.json").read_text())
    r = data[controller]
    assert "stop_reason" in r and "_meta" in data
    with (report / f"{controller}.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == r["steps"], (len(rows), r["steps"])
    assert all(None not in row.values() and "" not in row.values() for row in rows)  # no torn last line
    t = np.array([float(row["t"]) for row in rows]) if rows else np.zeros(0)
    eta = np.array([[float(row[f"eta_{a}"]) for a in "xyz"] for row in rows]).reshape(-1, 3)
    ref = np.array([[float(row[f"eta_ref_{a}"]) for a in "xyz"] for row in rows]).reshape(-1, 3)
    return r, t, np.linalg.norm(ref - eta, axis=1)


def read_truth(path: Path) -> list[dict]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(None not in row.values() for row in rows)
    return rows


def safe_end(truth_rows: list[dict], last_s: float = 2.0) -> tuple[bool, str]:
    """Landed (disarmed, on the ground) or holding (a hold mode, staying within 1.5 m of one point,
    against the scenario's disturbance) over the last `last_s` simulated seconds of the truth log."""
    t_end = float(truth_rows[-1]["t_s"])
    tail = [r for r in truth_rows if float(r["t_s"]) >= t_end - last_s]
    modes = {r["mode"] for r in tail}
    pos = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["z_m"])] for r in tail])
    excursion = float(np.linalg.norm(pos - pos.mean(axis=0), axis=1).max())
    armed = {r["armed"] for r in tail}
    z = pos[-1, 2]
    if armed == {"0"} and z < 0.2:
        return True, f"landed (z {z:.2f} m)"
    holding = modes <= {"AUTO.LOITER", "POSCTL", "AUTO.LAND"} and excursion < 1.5
    return holding, f"modes {sorted(modes)}, within {excursion:.2f} m of a point over {last_s:g} s, z {z:.2f} m"


def plant_counters(text: str) -> dict:
    m = re.search(r"sitl-plant counters: (\{.*\})", text)
    assert m, text[-2000:]
    return json.loads(m.group(1))
