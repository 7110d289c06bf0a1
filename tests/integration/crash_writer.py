"""A flight's writers in a process of their own, to be killed: streams a trace CSV's rows through
the spool `offboard run --report` keeps (Trace(spool=...)) and through the MCAP recorder of
`offboard record` (one message per topic per step, as received over Zenoh), prints "written"
and waits for SIGKILL, which leaves exactly what a crash leaves.

    python -m tests.integration.crash_writer SOURCE.csv OUT_DIR
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from types import SimpleNamespace

from offboard.experiment.trace import Trace, read_rows
from offboard.telemetry import schema
from offboard.telemetry.listener import Event
from offboard.telemetry.recording import McapRecorder
from offboard.telemetry.sink import StepSample

STAMP0 = 1.7e9


def main(source: str, out_dir: str) -> int:
    rows = read_rows(source)
    out = Path(out_dir)
    spool = Trace("nominal", 1 / 30, spool=out / "nominal.csv.part")
    recorder = McapRecorder(out / "flight.mcap").open()
    for i, t in enumerate(rows["t"]):
        step = SimpleNamespace(
            **{
                k: rows[k][i]
                for k in (
                    "eta_ref",
                    "mu",
                    "mu_nmpc",
                    "mu_adaptive",
                    "d_hat_observer",
                    "d_hat_adaptive",
                    "solve_ms",
                    "iterations",
                    "ok",
                    "fallback",
                )
            }
        )
        spool.append(t, rows["eta"][i], rows["nu"][i], step, rows["d_true"][i], rows["step_ms"][i])
        sample = StepSample(
            "v0",
            i,
            t,
            tuple(rows["eta"][i]),
            tuple(rows["nu"][i]),
            tuple(step.eta_ref),
            tuple(step.mu),
            tuple(step.d_hat_observer),
            tuple(step.d_hat_adaptive),
            (),
            step.solve_ms,
            step.solve_ms,
            rows["step_ms"][i],
            5.0,
            "nominal",
            "track",
            mu_nmpc=tuple(step.mu_nmpc),
            iterations=step.iterations,
            ok=step.ok,
            fallback=step.fallback,
        )
        for topic, payload in schema.encode_step(sample, STAMP0 + t).items():
            recorder.write(
                Event(
                    "data",
                    schema.key(schema.DEFAULT_PREFIX, "v0", topic),
                    schema.DEFAULT_PREFIX,
                    "v0",
                    topic,
                    payload,
                    STAMP0 + t,
                )
            )
    print("written", flush=True)
    while True:  # the test kills us here: no close(), no footer, the spool's buffer lost
        time.sleep(1.0)


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
