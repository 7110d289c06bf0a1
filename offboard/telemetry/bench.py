"""Benchmark (not a test): telemetry latency controller -> watcher, and publish cost per step.

    python -m offboard.telemetry.bench [--steps 600] [--rate 30] [--port P]

A ZenohSink in this process publishes synthetic StepSamples at --rate; a real
`offboard watch --json` process (its own zenoh session, loopback TCP) prints each step it
reassembles. Latency = watcher receive time of the step's last topic - the wall time the
loop called publish() (same machine, same clock). Publish cost = time inside publish()
(what the control loop pays); thread cost = encode + 7 zenoh puts on the publisher thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from offboard.ports import free_port
from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions
from offboard.telemetry.sink import StepSample
from offboard.telemetry.zenoh_sink import ZenohSink


def _pct(values) -> dict:
    a = np.asarray(values, float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


def _sample(vid: str, k: int, dt: float) -> StepSample:
    t = k * dt
    eta = (math.cos(t), math.sin(t), 5.0, 0.1 * t)
    return StepSample(
        vid,
        k,
        t,
        eta,
        (0.5, 0.0, 0.0, 0.1),
        eta,
        (0.5, 0.0, 0.1, 0.0),
        (0.1, -0.05, 0.0, 0.0),
        (0.1, -0.05, 0.0, 0.0),
        tuple(0.1 * i for i in range(19)),
        4.2,
        5.1,
        6.3,
        9.0,
        "adaptive_mod",
        "Solve_Succeeded",
        mu_nmpc=(0.4, 0.0, 0.1, 0.0),
        mu_adaptive=(0.1, 0.0, 0.0, 0.0),
        iterations=5,
        link="OFFBOARD armed",
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--port", type=int, default=None, help="loopback TCP port (default: a free one)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)
    ep = f"tcp/127.0.0.1:{args.port or free_port('tcp')}"
    vid = "bench"
    watcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "offboard.cli",
            "watch",
            "--json",
            "--vehicle",
            vid,
            "--count",
            str(args.steps),
            "--timeout",
            str(args.steps / args.rate + 60),
            "--zenoh-listen",
            ep,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    time.sleep(1.5)  # watcher's session up before the first step
    sink = ZenohSink(vid, ZenohOptions(connect=(ep,)), queue_size=64)
    thread_ms: list[float] = []
    send = sink._send

    def timed_send(sample):
        t0 = time.perf_counter()
        send(sample)
        thread_ms.append((time.perf_counter() - t0) * 1e3)

    sink._send = timed_send
    sink.open()
    time.sleep(1.0)  # routes settle (the first steps would be lost)
    dt = 1.0 / args.rate
    publish_us, sent_wall = [], {}
    start = time.monotonic()
    for k in range(args.steps):
        s = _sample(vid, k, dt)
        sent_wall[k] = time.time()
        t0 = time.perf_counter_ns()
        sink.publish(s)
        publish_us.append((time.perf_counter_ns() - t0) / 1e3)
        time.sleep(max(0.0, start + (k + 1) * dt - time.monotonic()))
    try:
        out, _ = watcher.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        watcher.kill()
        out, _ = watcher.communicate()
    sink.close()
    lat = [
        (r["rx_s"] - sent_wall[r["seq"]]) * 1e3
        for r in map(json.loads, out.decode().splitlines())
        if r["seq"] in sent_wall
    ]
    figures = {
        "rate_hz": args.rate,
        "steps": args.steps,
        "received_steps": len(lat),
        "latency_ms": _pct(lat) if lat else None,
        "publish_call_us": _pct(publish_us),
        "publisher_thread_ms_per_step": _pct(thread_ms),
        "sink": sink.counters(),
        "payload_bytes_per_step": sum(
            len(json.dumps(p)) for p in schema.encode_step(_sample(vid, 1, dt), time.time(), sink.counters()).values()
        ),
    }
    if args.json:
        print(json.dumps(figures))
    else:
        la = figures["latency_ms"] or {}
        pc, th = figures["publish_call_us"], figures["publisher_thread_ms_per_step"]
        print(
            f"telemetry bench: {args.steps} steps at {args.rate:g} Hz over {ep}, "
            f"{figures['payload_bytes_per_step']} B JSON per step (7 topics)"
        )
        print(
            f"  controller -> watcher latency: p50 {la.get('p50', math.nan):.2f} ms, "
            f"p99 {la.get('p99', math.nan):.2f} ms, "
            f"max {la.get('max', math.nan):.2f} ms ({len(lat)}/{args.steps} steps received)"
        )
        print(
            f"  publish() in the loop:         p50 {pc['p50']:.1f} us, p99 {pc['p99']:.1f} us, max {pc['max']:.1f} us"
        )
        print(f"  publisher thread per step:     p50 {th['p50']:.3f} ms, p99 {th['p99']:.3f} ms")
        c = figures["sink"]
        print(
            f"  sink: {c['published']}/{c['queued']} published, {c['dropped_queue_full']} dropped, "
            f"{c['publish_failed']} failed"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
