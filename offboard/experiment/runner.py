"""In-process closed loop: a controller stack flying the eq. (40) plant, step by step."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from flightspec import ScenarioSpec
from offboard.config import OffboardConfig
from offboard.controllers import ControllerKind, ControlStack
from offboard.experiment.trace import Trace
from offboard.model import DisturbedPlant


@dataclass(frozen=True)
class RunSettings:
    duration_s: float | None = None  # None: the scenario's duration
    plant_substeps: int = 10  # RK4 sub-steps per control period (300 Hz at 30 Hz)
    seed: int = 0  # for the vehicle's [sensor_noise]


class ClosedLoop:
    """One controller stack flying the plant, one control period per `step()`.

    The plant's truth (xi, autopilot response, sensor noise) is the vehicle file's unless the
    scenario's [plant] overrides it; the controller believes the vehicle file.
    `run_closed_loop` runs one to the end; `offboard bench` advances several in lockstep
    so that a load spike on the shared machine hits every solver alike."""

    def __init__(
        self,
        kind: ControllerKind,
        config: OffboardConfig,
        scenario: ScenarioSpec,
        settings: RunSettings = RunSettings(),
        solver=None,
    ):
        ctrl = config.controller
        self.dt = ctrl.dt
        self._settings = settings
        truth = scenario.plant
        response = truth.response if truth.response is not None else config.vehicle.response
        self._plant = DisturbedPlant(truth.apply(config.vehicle.xi), config.vehicle.offset_m[:2], response)
        self._disturbance = scenario.disturbance.value
        self.stack = ControlStack(
            kind, config.vehicle, ctrl, scenario.reference, oracle_disturbance=self._disturbance, solver=solver
        )
        duration = settings.duration_s if settings.duration_s is not None else scenario.duration_s
        self.steps = int(round(duration / self.dt))
        self.trace = Trace(kind.value, self.dt)
        if self.stack.adaptive is not None:  # for the time-at-projection-limit metric
            self.trace.estimate_bounds = self.stack.adaptive.bounds.copy()
        self._x = np.concatenate([scenario.eta0, scenario.nu0]).astype(float)
        noise = truth.sensor_noise if truth.sensor_noise is not None else config.vehicle.sensor_noise
        self._noise_sigma = (
            np.array([noise.position_m] * 3 + [noise.yaw_rad] + [noise.velocity_m_s] * 3 + [noise.yaw_rate_rad_s])
            if noise.enabled
            else None
        )
        self._rng = np.random.default_rng(settings.seed)
        self._k = 0
        self.parts: list[dict] = []  # per step: time per part of the control step (ms)

    @property
    def done(self) -> bool:
        return self._k >= self.steps

    def step(self) -> None:
        t = self._k * self.dt
        x = self._x
        measured = x if self._noise_sigma is None else x + self._noise_sigma * self._rng.standard_normal(8)
        start = time.perf_counter()
        out = self.stack.step(t, measured[:4], measured[4:])
        step_ms = (time.perf_counter() - start) * 1e3
        self.trace.append(t, x[:4], x[4:], out, self._disturbance(t), step_ms)  # the truth
        self.parts.append(dict(self.stack.parts_ms))
        self._x = self._plant.step(x, out.mu, t, self.dt, self._disturbance, self._settings.plant_substeps)
        self._k += 1


def run_closed_loop(
    kind: ControllerKind,
    config: OffboardConfig,
    scenario: ScenarioSpec,
    settings: RunSettings = RunSettings(),
    solver=None,
) -> Trace:
    loop = ClosedLoop(kind, config, scenario, settings, solver)
    while not loop.done:
        loop.step()
    return loop.trace
