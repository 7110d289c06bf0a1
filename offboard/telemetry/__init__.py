"""Telemetry: what the control loop publishes, and the tools that listen.

    sink.py        StepSample (one control period) and the TelemetrySink protocol
    schema.py      keys, JSON payloads, JSON Schemas (pure; shared by every side)
    session.py     zenoh sessions from CLI flags, the same way in every command
    zenoh_sink.py  ZenohSink: bounded drop-oldest queue -> publisher thread -> zenoh
    listener.py    subscriber side: events off zenoh threads, steps reassembled by seq
    recording.py   MCAP writer/reader, Trace rebuilt from a recording or a report CSV
    bench.py       latency / publish-cost benchmark (python -m offboard.telemetry.bench)

Wire format and units: docs/telemetry.md. The plant's ground truth is published by
sitl_plant/telemetry.py with the same schema (the packages never import each other).
"""
