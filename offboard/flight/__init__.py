"""The parts of the flight loop (offboard/loop.py), which hands each of them what it needs.

settings.py   LoopSettings: rate, scenario, start, timeouts, what the companion may do
result.py     StopReason (the exit status) and FlightResult
sequence.py   Phase, the transitions, and the Sequence: the current phase, stops, the hold
phases.py     the start-up phases (preflight, stream, engage, arm, take-off), hold and done
climb.py      the climb to the scenario's start
track.py      the scenario flown by the control stack
safety.py     the verdicts: start checks, the floor, the geofence, stale telemetry, takeover (pure)
watch.py      the checks of every period acting on those verdicts (link lost, takeover, staleness, stop)
output.py     the setpoint boundary: clamp, floor, fence, finite, frame conversion, send
recovery.py   an exception in a period -> a hold and the minimal hold cycle
handback.py   the hold or landing a flight ends in
recorder.py   the trace, the timing figures (stats.py) and the telemetry samples (sample.py)
events.py     the flight's event log
"""
