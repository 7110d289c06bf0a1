"""In-process closed loop: a controller stack flying the eq. (40) plant, step by step."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from offboard.config import OffboardConfig
from offboard.controllers import ControllerKind, ControlStack
from offboard.experiment.trace import Trace
from offboard.model import DisturbedPlant
from quadsim.spec import ScenarioSpec


@dataclass(frozen=True)
class RunSettings:
    duration_s: float | None = None   # None: the scenario's duration
    plant_substeps: int = 10          # RK4 sub-steps per control period (300 Hz at 30 Hz)


def run_closed_loop(kind: ControllerKind, config: OffboardConfig, scenario: ScenarioSpec,
                    settings: RunSettings = RunSettings(), solver=None) -> Trace:
    ctrl = config.controller
    dt = ctrl.dt
    plant_xi = scenario.plant.apply(config.vehicle.xi)
    response = scenario.plant.response if scenario.plant.response is not None else config.vehicle.response
    plant = DisturbedPlant(plant_xi, config.vehicle.offset_m[:2], response)
    disturbance = scenario.disturbance.value
    stack = ControlStack(kind, config.vehicle, ctrl, scenario.reference,
                         oracle_disturbance=disturbance, solver=solver)
    duration = settings.duration_s if settings.duration_s is not None else scenario.duration_s
    steps = int(round(duration / dt))
    trace = Trace(kind.value, dt)
    x = np.concatenate([scenario.eta0, scenario.nu0]).astype(float)
    for k in range(steps):
        t = k * dt
        start = time.perf_counter()
        out = stack.step(t, x[:4], x[4:])
        step_ms = (time.perf_counter() - start) * 1e3
        trace.append(t, x[:4], x[4:], out, disturbance(t), step_ms)
        x = plant.step(x, out.mu, t, dt, disturbance, settings.plant_substeps)
    return trace
