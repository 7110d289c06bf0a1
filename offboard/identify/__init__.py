"""`offboard identify`: the 19 parameters xi of eq. (4)-(6) from a recorded flight.

    log.py         Trace CSV -> FlightLog (validated, uniformly sampled segments)      I/O
    filters.py     zero-phase filter F, applied to both sides; exact for a held command
    regression.py  eq. (6) by axis, identifiability, ridge toward the prior, errors     pure
    core.py        dead-time / lag search, the fit, validation on a second log         pure
    report.py      config TOML with xi replaced, fit report JSON + PNG, the table      I/O

The flight: config/scenarios/identify.toml (multisine around hover). The input is the
command actually sent (mu), the output the measured body velocity nu; a calm flight is
assumed (d = 0 in eq. 40).
"""

from offboard.identify.core import Identification, IdentifyOptions, Timing, identify, validate
from offboard.identify.log import FlightLog, LogError, flight_log, load_flight_log
from offboard.identify.regression import FitOptions

__all__ = [
    "IdentifyOptions",
    "Identification",
    "Timing",
    "identify",
    "validate",
    "FlightLog",
    "LogError",
    "flight_log",
    "load_flight_log",
    "FitOptions",
]
