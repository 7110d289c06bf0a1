"""A stand-in controller for telemetry tests: feeds StepSamples through ZenohSink at a fixed rate.

python -m tests.integration.telemetry_driver --vehicle-id v1 --zenoh-connect tcp/127.0.0.1:PORT
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

from offboard.telemetry.session import ZenohOptions, add_zenoh_args
from offboard.telemetry.sink import StepSample
from offboard.telemetry.zenoh_sink import ZenohSink


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--vehicle-id", required=True)
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--controller", default="mod")
    add_zenoh_args(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    sink = ZenohSink(
        args.vehicle_id,
        ZenohOptions.from_args(args),
        running_config={"controller": args.controller, "rate_hz": args.rate},
    ).open()
    dt = 1.0 / args.rate
    start = time.monotonic()
    k = 0
    print("driver started", flush=True)
    while time.monotonic() - start < args.duration:
        t = k * dt
        eta = (math.cos(t), math.sin(t), 1.0, t % math.pi)
        ref = (math.cos(t) + 0.01, math.sin(t), 1.0, t % math.pi)
        sink.publish(
            StepSample(
                args.vehicle_id,
                k,
                t,
                eta,
                (0.1, 0.0, 0.0, 0.1),
                ref,
                (0.2, 0.0, 0.0, 0.0),
                (0.01, 0.0, 0.0, 0.0),
                (0.0,) * 4,
                (),
                5.0,
                6.0,
                7.0,
                8.0,
                args.controller,
                "ok",
                link="offboard",
            )
        )
        k += 1
        time.sleep(max(0.0, start + k * dt - time.monotonic()))
    sink.close()
    print(f"driver done: {sink.summary()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
