"""The controller's settings ([controller] of a vehicle file): rate, horizon, cost, weights,
bounds, estimator gains. Parsed by offboard/config.py; read by the control stack."""

from __future__ import annotations

from dataclasses import dataclass, field

from flightspec.autopilot import ResponseSpec
from offboard.controllers.solvers import DEFAULT_SOLVER
from offboard.estimators.adaptive_law import AdaptiveGains

COSTS = ("feedforward", "paper")


@dataclass(frozen=True)
class ControllerConfig:
    rate_hz: float = 30.0
    horizon_steps: int = 30
    cost: str = "feedforward"
    Q: tuple[float, ...] = (1.5,) * 4
    R: tuple[float, ...] = (1.0,) * 4
    R_rate: tuple[float, ...] = (0.0,) * 4
    mu_max: tuple[float, ...] = (4.0, 4.0, 5.0, 3.0)
    nu_max: tuple[float, ...] = (5.0, 5.0, 5.0, 3.0)
    solver: str = DEFAULT_SOLVER  # one of offboard.controllers.solvers.SOLVERS; "ipopt" is the paper's
    K_o: tuple[float, ...] = (6.0,) * 4
    # the observer's bandwidth is capped at observer_delay_margin / dead time per axis
    observer_delay_margin: float = 0.35
    adaptive: AdaptiveGains = field(default_factory=AdaptiveGains)
    # what the controller believes of the autopilot's response; None: the vehicle file's
    prediction: ResponseSpec | None = None
    # the link's round trip as measured before the flight (TIMESYNC; never read from a file): a pure,
    # known delay the prediction rolls over on top of the autopilot's dead time. Unlike that dead time it
    # does not slow the observer: the observer compares the state with the command that acted on it, so
    # a delay known to a few milliseconds is not inside its loop (docs/derivation.md, section 8)
    link_round_trip_s: float = 0.0
    # |d mu / dt| per axis; None: derived from the autopilot's acceleration limit (inf if none)
    mu_rate_max: tuple[float, ...] | None = None
    # > 0: the reported velocity's drift against the reported position is estimated with this time
    # constant and taken out of the state the controller sees (offboard/controllers/velocity_bias.py)
    velocity_bias_tau_s: float = 0.0

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz
