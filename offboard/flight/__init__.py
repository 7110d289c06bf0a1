"""Parts the flight loop (offboard/loop.py) is handed: the safety monitor and the stats recorder.

safety.py   start checks, the altitude floor, the geofence, the stale-telemetry limit (pure math)
stats.py    per-period timing and counts -> the `timing` block of results.json
"""
