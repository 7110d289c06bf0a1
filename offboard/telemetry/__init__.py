"""Telemetry: what the control loop publishes, and the tools that listen.

    sink.py        StepSample (one control period) and the TelemetrySink protocol
    schema.py      keys, JSON payloads, JSON Schemas (pure; shared by every side)
    session.py     zenoh sessions from CLI flags, the same way in every command
    threaded.py    ThreadedSink: the bounded drop-oldest queue and thread every transport shares
    zenoh_sink.py  ZenohSink: JSON on our keys over zenoh
    ros2_sink.py   Ros2Sink: standard ROS 2 messages on rmw_zenoh's keys (`run --ros2`), and the
                   one mapping from our JSON topics to ROS 2 messages (also used by recording.py)
    foxglove_sink.py  FoxgloveSink: a live Foxglove WebSocket (`run --foxglove`)
    live.py        --ros2 / --foxglove flags -> sinks, and the tee the loop publishes to
    listener.py    subscriber side: events off zenoh threads, steps reassembled by seq
    recording.py   MCAP writer/reader, Trace rebuilt from a recording or a report CSV
    bench.py       latency / publish-cost benchmark (python -m offboard.telemetry.bench)

Wire format and units: docs/telemetry.md. The plant's ground truth is published by
sitl_plant/telemetry.py with the same schema (the packages never import each other).
"""
