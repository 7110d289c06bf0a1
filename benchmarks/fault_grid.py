"""The loss x delay grid: paper-scenario flights of `offboard run` through `offboard impair`
against `sitl-plant`, both at --speedup 2 (delays are simulated milliseconds: the relay gets
half of them in wall time). Prints one row per cell and writes <out>/grid.json.

    python benchmarks/fault_grid.py --out results/fault_grid              # the full 3 x 3 grid
    python benchmarks/fault_grid.py --cells 0.2:50 0:150 --phase tracking

--phase flight impairs from the first datagram (takeoff and approach included); tracking starts
the relay paused and switches it on (SIGUSR1) when the scenario starts."""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from offboard.ports import free_instances, free_port

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "config" / "scenarios" / "paper.toml"
SPEEDUP = 2.0


def fly(
    loss: float, delay_ms: float, phase: str, duration: float, out: Path, controller: str, config: Path | None = None
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    inst, port = free_instances(1, start=400 + os.getpid() % 300, stop=999)[0], free_port()
    procs = {}

    def start(name, *argv):
        fh = (out / f"{name}.log").open("wb")
        procs[name] = (
            subprocess.Popen([sys.executable, "-m", *argv], cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT),
            fh,
        )
        return procs[name][0]

    def text(name):
        return (out / f"{name}.log").read_text(errors="replace")

    try:
        start(
            "plant",
            "sitl_plant.cli",
            "--instance",
            str(inst),
            "--bind",
            "127.0.0.1",
            "--speedup",
            str(SPEEDUP),
            "--gcs-target",
            f"127.0.0.1:{free_port()}",
            "--truth-log",
            str(out / "truth.csv"),
        )
        relay = start(
            "impair",
            "offboard.cli",
            "impair",
            "--listen",
            f"127.0.0.1:{port}",
            "--forward",
            f"127.0.0.1:{14580 + inst}",
            "--loss",
            str(loss),
            "--delay",
            str(delay_ms / SPEEDUP),
            "--seed",
            "1",
            "--stats",
            str(out / "impair.json"),
            *(("--start-paused",) if phase == "tracking" else ()),
        )
        t0 = time.monotonic()
        while "impair:" not in text("impair") and time.monotonic() - t0 < 20:
            time.sleep(0.05)
        run = start(
            "run",
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpout:127.0.0.1:{port}",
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
            str(out / "report"),
            "--force",
            "--no-figures",
            "--telemetry",
            "off",
            *(("--config", str(config)) if config else ()),
        )
        switched = phase != "tracking"
        t0 = time.monotonic()
        while run.poll() is None and time.monotonic() - t0 < duration / SPEEDUP + 120:
            if not switched and "at the start" in text("run"):
                relay.send_signal(signal.SIGUSR1)
                switched = True
            time.sleep(0.05)
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
        rc = run.wait(timeout=30)
        time.sleep(3.0)  # let the vehicle's hold settle before looking at the end state
    finally:
        for name in ("run", "impair", "plant"):
            if name in procs:
                p, fh = procs[name]
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
                    try:
                        p.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
                fh.close()
    row = {"loss": loss, "delay_ms": delay_ms, "phase": phase, "run_exit": rc}
    results = out / "report" / "results.json"
    if results.exists():
        r = json.loads(results.read_text())[controller]
        with (out / "report" / f"{controller}.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        t = np.array([float(x["t"]) for x in rows])
        e = np.array([np.linalg.norm([float(x[f"eta_ref_{a}"]) - float(x[f"eta_{a}"]) for a in "xyz"]) for x in rows])
        row.update(
            stop_reason=r["stop_reason"],
            steps=r["steps"],
            csv_rows=len(rows),
            rmse_after_10s_m=r.get("pos_rmse_after_10s_m"),
            max_err_after_10s_m=float(e[t >= 10].max()) if np.any(t >= 10) else None,
            deadline_misses=r.get("deadline_misses"),
            loop_p99_ms=r["loop_ms"]["p99"],
            stale_steps=r.get("stale_steps"),
        )
    else:
        row.update(stop_reason="no report", steps=0)
    last = text("run").strip().splitlines()[-3:]
    row["last_lines"] = last
    sys.path.insert(0, str(REPO))
    from tests.integration.faultkit import read_truth, safe_end

    ok, why = safe_end(read_truth(out / "truth.csv"))
    row["safe_end"], row["end_state"] = ok, why
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "results" / "fault_grid")
    ap.add_argument(
        "--cells",
        nargs="*",
        default=None,
        metavar="LOSS:DELAY_MS",
        help="cells to fly (default the 3x3 grid 0/0.05/0.2 x 0/50/150)",
    )
    ap.add_argument("--phase", choices=("flight", "tracking"), default="flight")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--controller", default="adaptive_mod")
    ap.add_argument("--config", type=Path, default=None, help="controller/vehicle TOML for `offboard run`")
    args = ap.parse_args()
    cells = (
        [tuple(float(v) for v in c.split(":")) for c in args.cells]
        if args.cells
        else [(lo, d) for lo in (0.0, 0.05, 0.2) for d in (0.0, 50.0, 150.0)]
    )
    rows = []
    for loss, delay in cells:
        row = fly(
            loss,
            delay,
            args.phase,
            args.duration,
            args.out / f"{args.phase}-{loss:g}-{delay:g}",
            args.controller,
            args.config,
        )
        rows.append(row)
        print(
            f"loss {loss:>4.0%} delay {delay:>4.0f} ms [{args.phase}]: {row['stop_reason']:<14} "
            f"rmse>10s {row.get('rmse_after_10s_m') or float('nan'):7.3f} m  max|e|>10s "
            f"{row.get('max_err_after_10s_m') or float('nan'):6.2f} m  misses {row.get('deadline_misses')}  "
            f"p99 {row.get('loop_p99_ms') or float('nan'):5.1f} ms  safe end: {row['safe_end']} ({row['end_state']})",
            flush=True,
        )
    clean = next((r for r in rows if r["loss"] == 0 and r["delay_ms"] == 0), None)
    if clean and clean.get("rmse_after_10s_m"):
        for r in rows:
            if r.get("rmse_after_10s_m"):
                r["ratio_to_clean"] = r["rmse_after_10s_m"] / clean["rmse_after_10s_m"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"grid-{args.phase}.json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
