"""Soak: a long looping flight (lemniscate) through the impairment relay (5% loss) with Zenoh
watchers attached (a router, `offboard watch --json` and `offboard record`), real time.

    python benchmarks/soak.py --duration 600 --out results/soak

Samples the controller's resident memory every 2 s and, at the end, prints and writes
(<out>/soak.json): memory growth after the first minute, loop/step time per minute (from the
report's CSV), the report's completeness and the watchers' counts. Exit 1 if a criterion fails:
memory growth >= 5 % while flying (the report written after the flight reads the spooled rows
back once; that peak is reported apart), last-minute median step time > 1.5x the second minute's, incomplete report."""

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
LEMNISCATE = REPO / "config" / "scenarios" / "lemniscate.toml"


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="flight seconds (default 600)")
    ap.add_argument("--loss", type=float, default=0.05)
    ap.add_argument("--out", type=Path, default=REPO / "results" / "soak")
    ap.add_argument("--controller", default="adaptive_mod")
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    py = sys.executable
    inst = free_instances(1, start=300 + os.getpid() % 300, stop=999)[0]
    relay_port = free_port()
    ep = f"tcp/127.0.0.1:{free_port('tcp')}"
    procs: dict[str, subprocess.Popen] = {}
    logs = {}

    def start(name, *argv):
        logs[name] = (out / f"{name}.log").open("wb")
        procs[name] = subprocess.Popen(
            [py, "-m", *argv], cwd=REPO, env=env, stdout=logs[name], stderr=subprocess.STDOUT
        )
        return procs[name]

    def log_text(name):
        logs[name].flush()
        return (out / f"{name}.log").read_text(errors="replace")

    def wait_text(name, text, timeout=30):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in log_text(name):
                return True
            time.sleep(0.1)
        raise RuntimeError(f"{name}: no {text!r}: {log_text(name)[-1000:]}")

    zenoh = ("--zenoh-mode", "client", "--zenoh-connect", ep)
    started = time.monotonic()
    samples: list[tuple[float, int]] = []
    try:
        start("router", "offboard.cli", "router", "--listen", ep)
        wait_text("router", "listening")
        start(
            "plant",
            "sitl_plant.cli",
            "--instance",
            str(inst),
            "--bind",
            "127.0.0.1",
            "--scenario",
            str(LEMNISCATE),
            "--gcs-target",
            f"127.0.0.1:{free_port()}",
        )
        start(
            "impair",
            "offboard.cli",
            "impair",
            "--listen",
            f"127.0.0.1:{relay_port}",
            "--forward",
            f"127.0.0.1:{14580 + inst}",
            "--loss",
            str(args.loss),
            "--seed",
            "1",
            "--stats",
            str(out / "impair.json"),
        )
        wait_text("impair", "impair:")
        start("record", "offboard.cli", "record", "--out", str(out / "soak.mcap"), "--force", *zenoh)
        wait_text("record", "recording to")
        watch_out = (out / "watch.jsonl").open("wb")
        procs["watch"] = subprocess.Popen(
            [py, "-m", "offboard.cli", "watch", "--json", *zenoh],
            cwd=REPO,
            env=env,
            stdout=watch_out,
            stderr=subprocess.DEVNULL,
        )
        run = start(
            "run",
            "offboard.cli",
            "run",
            "--arm",
            "--connect",
            f"udpout:127.0.0.1:{relay_port}",
            "--solver",
            "rti",
            "--controller",
            args.controller,
            "--scenario",
            str(LEMNISCATE),
            "--duration",
            str(args.duration),
            "--report",
            str(out / "report"),
            "--force",
            "--no-figures",
            "--realtime",
            *zenoh,
        )
        t0 = time.monotonic()
        flight_over_s = None  # when the loop stopped: after it comes the report (rows read back, figures)
        run_log = out / "run.log"
        while run.poll() is None:
            kib = rss_kib(run.pid)
            if kib is not None:
                samples.append((time.monotonic() - t0, kib))
            if flight_over_s is None and run_log.exists() and "stopped:" in run_log.read_text(errors="replace"):
                flight_over_s = time.monotonic() - t0
            time.sleep(2.0)
            if time.monotonic() - t0 > args.duration + 180:
                run.send_signal(signal.SIGINT)
        rc = run.wait()
    finally:
        for name in ("watch", "record", "impair", "plant", "router", "run"):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for fh in logs.values():
            fh.close()
    wall = time.monotonic() - started

    # -- figures --
    report = out / "report"
    data = json.loads((report / "results.json").read_text())
    r = data[args.controller]
    with (report / f"{args.controller}.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(x["t"]) for x in rows])
    step_ms = np.array([float(x["step_ms"]) for x in rows])
    minutes = int(t[-1] // 60) + 1 if len(t) else 0
    per_minute = [
        float(np.median(step_ms[(t >= 60 * m) & (t < 60 * (m + 1))]))
        for m in range(minutes)
        if np.any((t >= 60 * m) & (t < 60 * (m + 1)))
    ]
    flight = [(s, k) for s, k in samples if flight_over_s is None or s < flight_over_s]
    report_peak = max((k for s, k in samples if flight_over_s is not None and s >= flight_over_s), default=None)
    ref_kib = next((k for s, k in flight if s >= 60.0), None)
    later = [k for s, k in flight if s >= 60.0]
    growth = (max(later) - ref_kib) / ref_kib if ref_kib else float("nan")
    from mcap.reader import make_reader

    with (out / "soak.mcap").open("rb") as fh:
        mcap_messages = make_reader(fh).get_summary().statistics.message_count
    watch_lines = sum(1 for _ in (out / "watch.jsonl").open("rb"))
    impair = json.loads((out / "impair.json").read_text())
    summary = {
        "duration_s": args.duration,
        "wall_s": round(wall, 1),
        "run_exit": rc,
        "stop_reason": r.get("stop_reason"),
        "steps": r["steps"],
        "expected_steps": int(args.duration * 30),
        "csv_rows": len(rows),
        "rss_kib_at_60s": ref_kib,
        "rss_kib_max_after_60s": max(later) if later else None,
        "rss_kib_final": flight[-1][1] if flight else None,
        "memory_growth_after_60s": round(growth, 4),
        "rss_kib_report_peak": report_peak,  # after the flight: the report reads the rows back once
        "step_ms_median_per_minute": [round(v, 3) for v in per_minute],
        "loop_ms": r.get("loop_ms"),
        "deadline_misses": r.get("deadline_misses"),
        "stale_steps": r.get("stale_steps"),
        "pos_rmse_m": r.get("pos_rmse_m"),
        "pos_rmse_after_10s_m": r.get("pos_rmse_after_10s_m"),
        "telemetry": r.get("telemetry"),
        "mcap_messages": mcap_messages,
        "watch_lines": watch_lines,
        "impair": {k: impair[k] for k in ("controller->plant", "plant->controller")},
        "rss_kib_samples": flight[::15],  # every 30 s
    }
    (out / "soak.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    failures = []
    if not growth < 0.05:
        failures.append(f"memory grew {growth:.1%} after the first minute")
    if len(per_minute) >= 3 and per_minute[-1] > 1.5 * per_minute[1]:
        failures.append(f"step time grew: {per_minute[1]:.2f} -> {per_minute[-1]:.2f} ms")
    if r.get("stop_reason") != "completed" or len(rows) != r["steps"] or r["steps"] < 0.97 * args.duration * 30:
        failures.append("report incomplete")
    for f in failures:
        print("FAIL:", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
