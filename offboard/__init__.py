"""offboard: a MAVLink companion controller flying NMPC with estimators of unmodeled dynamics.

    vehicle ──MAVLink──> link/ ──state──> loop.py ──> estimators/ (momentum observer, adaptive law)
                                              │              │
                                              └──> controllers/ (NMPC over a pluggable solver)
                                              │
    vehicle <──setpoints── link/ <──command───┘──> telemetry/ (Zenoh)

The math (model/, estimators/, controllers/, frames.py) imports only numpy and casadi.
"""
