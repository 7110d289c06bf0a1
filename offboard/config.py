"""The companion's configuration: the vehicle file's [vehicle] (what the controller
believes) and [controller] (rate, horizon, cost, weights, bounds, estimator gains)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from flightspec import Section, SpecError, VehicleSpec, load_toml, parse_vehicle
from flightspec.autopilot import ResponseSpec
from offboard.controllers.settings import COSTS, ControllerConfig
from offboard.controllers.solvers import SOLVERS
from offboard.estimators.adaptive_law import AdaptiveGains

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "m100.toml"


@dataclass(frozen=True)
class OffboardConfig:
    vehicle: VehicleSpec
    controller: ControllerConfig
    source: str


def _vec4(sec: Section, key: str, default, **kw) -> tuple[float, ...]:
    return sec.vector(key, 4, default, **kw)


def parse_controller(sec: Section) -> ControllerConfig:
    d = ControllerConfig()
    cfg = ControllerConfig(
        rate_hz=sec.number("rate_hz", d.rate_hz, positive=True, max=1000),
        horizon_steps=sec.integer("horizon_steps", d.horizon_steps, min=2, max=400),
        cost=sec.string("cost", d.cost, choices=COSTS),
        Q=_vec4(sec, "Q", d.Q, min=0),
        R=_vec4(sec, "R", d.R, positive=True),
        R_rate=_vec4(sec, "R_rate", d.R_rate, min=0),
        mu_max=_vec4(sec, "mu_max", d.mu_max, positive=True),
        nu_max=_vec4(sec, "nu_max", d.nu_max, positive=True),
        solver=sec.string("solver", d.solver, choices=SOLVERS),
        K_o=d.K_o,
        adaptive=d.adaptive,
        mu_rate_max=sec.vector("mu_rate_max", 4, positive=True) if sec.has("mu_rate_max") else None,
        velocity_bias_tau_s=sec.number("velocity_bias_tau_s", d.velocity_bias_tau_s, min=0, max=60),
    )
    obs = sec.section("observer", optional=True)
    if obs is not None:
        cfg = replace(
            cfg,
            K_o=_vec4(obs, "K_o", d.K_o, positive=True),
            observer_delay_margin=obs.number("delay_margin", d.observer_delay_margin, positive=True),
        )
        obs.finish()
    pred = sec.section("prediction", optional=True)
    if pred is not None:
        cfg = replace(
            cfg,
            prediction=ResponseSpec(
                dead_time_s=_vec4(pred, "dead_time_s", (0.0,) * 4, min=0, max=5),
                lag_s=_vec4(pred, "lag_s", (0.0,) * 4, min=0, max=10),
            ),
        )
        pred.finish()
    ad = sec.section("adaptive", optional=True)
    if ad is not None:
        g = AdaptiveGains()
        cfg = replace(
            cfg,
            adaptive=AdaptiveGains(
                Lambda=_vec4(ad, "Lambda", g.Lambda, min=0),
                K_sigma=_vec4(ad, "K_sigma", g.K_sigma, min=0),
                gamma_inertia=_vec4(ad, "gamma_inertia", g.gamma_inertia, min=0),
                gamma_damping=_vec4(ad, "gamma_damping", g.gamma_damping, min=0),
                gamma_bias=_vec4(ad, "gamma_bias", g.gamma_bias, min=0),
                bound_inertia=ad.number("bound_inertia", g.bound_inertia, min=0),
                bound_damping=ad.number("bound_damping", g.bound_damping, min=0),
                bound_bias=ad.number("bound_bias", g.bound_bias, min=0),
                leakage=ad.number("leakage", g.leakage, min=0),
                antiwindup_rate=ad.number("antiwindup_rate", g.antiwindup_rate, min=0),
                projection_leakage=ad.number("projection_leakage", g.projection_leakage, min=0),
                engage_error=_vec4(ad, "engage_error", g.engage_error, positive=True),
            ),
        )
        ad.finish()
    sec.finish()
    return cfg


def load_config(path: str | Path | None = None) -> OffboardConfig:
    """Read and validate a vehicle file; raises SpecError naming file, key and problem."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    root = Section(path, load_toml(path))
    vehicle = parse_vehicle(root)
    ctrl_sec = root.section("controller", optional=True)
    controller = parse_controller(ctrl_sec) if ctrl_sec is not None else ControllerConfig()
    root.finish()
    return OffboardConfig(vehicle, controller, str(path))


__all__ = ["ControllerConfig", "OffboardConfig", "load_config", "parse_controller", "SpecError", "COSTS"]
