"""The simulation loop: physics at a fixed step, the vehicle logic, and the MAVLink I/O.

One thread, woken by `select` when a datagram arrives or the next stream is due.
On every wake the physics is advanced in fixed steps h (default 1/300 s of simulation
time) up to the clock's now, with the vehicle logic producing mu before each step and
its timers (offboard loss, landing, GUID_TIMEOUT) run after each step; then the received
messages are handled and the due streams sent. The clock is injected: `WallClock(S)`
runs simulation time at S x wall time (every timer and rate is in simulation time, so
--speedup scales all of them consistently); a fake clock makes the loop testable.

SimLoop owns time and the physics; the MAVLink side is handed to it in parts: what arrives goes
to sitl_plant.handlers, what is sent is built by sitl_plant.messages and sent by sitl_plant.outbox.

Disturbance clock (--disturbance-clock): d(t) of the scenario is evaluated at
- "scenario" (default): t = the companion's scenario time, so the disturbance and the
  reference share t = 0 when tracking starts. The plant cannot see when that is, so the
  companion tells it: NAMED_VALUE_FLOAT name "scn_t", value = scenario time (s), sent when
  tracking starts and then about once a second. The first one received in a flight sets
  t0 = now - value (later ones do not move it: d must not jump); d does not act before
  it, and a new flight (after a landing disarm) waits for a new one. A real autopilot
  ignores the message (PX4 turns it into a debug topic).
- "airborne": t = seconds since the vehicle first became airborne after arming;
- "boot": t = seconds since the plant started.
It never acts on the ground.
"""

from __future__ import annotations

import json
import math
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from sitl_plant.disturbance_cache import PREFETCH_S, DisturbanceCache
from sitl_plant.endpoint import Link, Received
from sitl_plant.handlers import SCENARIO_TIME_NAME, MavlinkHandlers
from sitl_plant.messages import PX4_NAMESPACE, MessageBuilder
from sitl_plant.modes import Vehicle
from sitl_plant.navigation import Navigation
from sitl_plant.outbox import Outbox
from sitl_plant.physics import ZERO4, PhysicsModel, Vec4
from sitl_plant.truth_log import TruthLog

# re-exported: where the loop's callers and tests have always found them
__all__ = ["PREFETCH_S", "PX4_NAMESPACE", "SCENARIO_TIME_NAME", "Clock", "LoopConfig", "SimLoop", "WallClock"]

RESPONSE_PUSH_HZ = 30.0  # re-send rate of a state-dependent command into the response model
MIN_WAKE_S = 0.02  # wake at least every 20 ms of sim time (timers, even with streams off)


class Clock(Protocol):
    def now(self) -> float: ...
    def wait(self, socks: list, timeout_sim_s: float) -> list: ...


class WallClock:
    """Simulation time = speedup x wall time since construction."""

    def __init__(self, speedup: float = 1.0):
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError("speedup must be > 0")
        self.speedup = speedup
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speedup

    def at_monotonic(self, t_mono_s: float) -> float:
        """The simulation time at an instant of time.monotonic() (a datagram's arrival)."""
        return (t_mono_s - self._t0) * self.speedup

    def wait(self, socks: list, timeout_sim_s: float) -> list:
        timeout = max(0.0, timeout_sim_s / self.speedup)
        if not socks:
            time.sleep(timeout)
            return []
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except InterruptedError:
            return []
        return ready


@dataclass
class LoopConfig:
    disturbance_clock: str = "scenario"  # scenario | airborne | boot (module docstring)
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # lat, lon, alt AMSL
    noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # pos m, vel m/s, yaw rad, yaw rate rad/s
    seed: int = 0
    truth_rate_hz: float = 30.0
    params: dict[str, float] = field(default_factory=dict)
    sysid: int = 1  # PX4: instance + 1 (as PX4's start script sets MAV_SYS_ID)
    gps_loss_at_s: float | None = None  # --gps-loss-at: s after lift-off (sitl_plant/navigation.py)
    gps_loss_for_s: float | None = None  # --gps-loss-for: None = for good


class SimLoop:
    """Clock -> physics steps (the vehicle's mu before each, its timers after) -> messages -> streams.

    The parts, each handed what it acts on: `messages` builds what the vehicle says, `outbox` sends
    the streams and announcements, `handlers` acts on what arrives; `faults`, `ignored`, `params`
    and `schedulers` are theirs, kept here under the names the loop's users know."""

    def __init__(
        self,
        plant: PhysicsModel,
        vehicle: Vehicle,
        disturbance: Callable[[float], Vec4],
        onboard_links: list[Link],
        gcs_links: list[Link],
        clock: Clock,
        config: LoopConfig | None = None,
        truth_log=None,
        disturbance_batch: Callable[[list], object] | None = None,
        truth_sink=None,
    ):
        self.plant = plant
        self.vehicle = vehicle
        self.disturbance = disturbance
        self.onboard_links = onboard_links
        self.gcs_links = gcs_links
        self.clock = clock
        self.cfg = config or LoopConfig()
        self.px4 = vehicle.px4
        self.sysid = self.cfg.sysid
        self.t_phys = 0.0
        self.mu: Vec4 = ZERO4
        self.airborne_t0: float | None = None
        self.scenario_t0: float | None = None  # t_phys at the companion's scenario t = 0
        self.received = 0
        self.disturbance_batch = disturbance_batch  # vectorised d (times -> rows), or None
        self._dcache = DisturbanceCache(disturbance)
        cfg = self.cfg
        self.messages = MessageBuilder(plant, vehicle, cfg.home, cfg.noise, cfg.seed, self.sysid)
        self.messages.nav = Navigation(self.px4, cfg.gps_loss_at_s, cfg.gps_loss_for_s)
        self.outbox = Outbox(onboard_links, gcs_links, self.messages, vehicle, clock)
        self.handlers = MavlinkHandlers(
            vehicle, self.messages, self.outbox, self.sysid, dict(cfg.params), self._start_scenario_clock
        )
        self.faults = self.handlers.faults
        self.ignored = self.handlers.ignored
        self.params = self.handlers.params
        self.schedulers = self.outbox.schedulers
        self._stop = False
        self._ready: list = []  # sockets the last wait found readable
        self._shaping = False  # the response model is being fed (a companion's command in use)
        self._pushed: tuple = (None, None, -math.inf)  # (setpoint, mu, t_phys) last pushed into it
        self._truth_log = TruthLog(truth_log) if truth_log is not None else None
        if self._truth_log is not None:
            self._truth_log.header()
        self._truth_next = 0.0
        self._truth_sink = truth_sink  # sitl_plant.telemetry.TruthPublisher or None
        self._sink_next = 0.0

    @property
    def links(self) -> list[Link]:
        return self.onboard_links + self.gcs_links

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ disturbance clock
    def _clock_origin(self) -> float | None:
        """t_phys at which the disturbance clock reads 0, or None before it started."""
        clock = self.cfg.disturbance_clock
        if clock == "boot":
            return 0.0
        return self.scenario_t0 if clock == "scenario" else self.airborne_t0

    def disturbance_time(self) -> float | None:
        """t at which d(.) is evaluated now, or None while it must not act (on the ground, clock not started)."""
        if self.plant.on_ground:
            return None
        t0 = self._clock_origin()
        return None if t0 is None else self.t_phys - t0

    def _start_scenario_clock(self, value_s: float) -> None:
        """The companion's scenario time: the first one of a flight sets t0 (later ones do not move it)."""
        if self.scenario_t0 is None and self.vehicle.armed:
            self.scenario_t0 = self.t_phys - value_s

    # ------------------------------------------------------------------ physics
    def advance(self, now: float) -> None:
        h = self.plant.h
        veh = self.vehicle
        dist = self._dcache.value
        if self.t_phys + h <= now:
            n_steps = int((now - self.t_phys) / h) + 1
            self._dcache.prefetch(self.disturbance_batch, self._clock_origin(), self.t_phys, h, n_steps)
        while self.t_phys + h <= now:
            mu, motors = veh.mu(self.plant.eta, h, self.plant.nu)
            self.mu = mu
            if veh.armed and self.airborne_t0 is None and not self.plant.on_ground:
                self.airborne_t0 = self.t_phys
            if self.plant.response is not None and veh.from_companion and motors:
                self._command_through_response(mu, veh.setpoint)
                self.plant.step(mu, self.disturbance_time(), dist, motors_on=motors, t=self.t_phys)
            else:
                self._shaping = False
                self.plant.step(mu, self.disturbance_time(), dist, motors_on=motors)
            self.t_phys += h
            if veh.armed and self.airborne_t0 is None and not self.plant.on_ground:
                self.airborne_t0 = self.t_phys
            if not veh.armed and self.plant.on_ground:
                self.airborne_t0 = self.scenario_t0 = None
            veh.update(self.t_phys, self.plant.eta, self.plant.on_ground, self.plant.nu, self.plant.mu_effective)

    def _command_through_response(self, mu: Vec4, setpoint) -> None:
        """Send a companion's command into the autopilot response model.

        A new setpoint is pushed at once; a command that drifts with the state (LOCAL_NED
        rotated by the current yaw, a yaw or position target) is re-sent at most at
        RESPONSE_PUSH_HZ, like a companion's stream, which keeps the dead-time history short."""
        if not self._shaping:
            self._shaping = True
            self.plant.reset_response(self.plant.mu_effective)
            self._pushed = (None, None, -math.inf)
        last_sp, last_mu, last_t = self._pushed
        if setpoint is not last_sp or (mu != last_mu and self.t_phys - last_t >= 1.0 / RESPONSE_PUSH_HZ):
            self.plant.command(self.t_phys, mu)
            self._pushed = (setpoint, mu, self.t_phys)

    # ------------------------------------------------------------------ main loop
    def run(self, until_s: float | None = None) -> None:
        while not self._stop:
            self.step_once()
            if until_s is not None and self.clock.now() >= until_s:
                self.advance(until_s + 1e-9)  # the physics to the end too (the step began before it)
                break
            nxt = min([s.next_due() for s in self.schedulers.values()] + [self.clock.now() + MIN_WAKE_S])
            socks = [s for link in self.links for s in link.fileno_list()]
            ready = self.clock.wait(socks, nxt - self.clock.now())
            self._ready = ready

    def step_once(self) -> None:
        now = self.clock.now()
        received = [rec for link in self.links for rec in link.receive(self._ready)]
        self._ready = []
        # Each message acts at its arrival: the physics runs up to it, then it is handled. A plant
        # woken late (a loaded host) so sees a setpoint stream as the vehicle would have, instead of
        # a gap in it as long as the delay (whose offboard-loss timer then fires, wrongly).
        when = self._arrival(now)
        for t, _, rec in sorted((when(rec), k, rec) for k, rec in enumerate(received)):
            self.advance(t)
            self.received += 1
            try:
                self.handlers.handle(rec, t)
            except Exception as exc:  # a message must never take the plant down
                self.handlers.fault("handler_error", f"{rec.msg.get_type()} {type(exc).__name__}")
        self.advance(now)
        self._watch_navigation(now)
        self.outbox.announce()
        self.outbox.send_due(now)
        if self._truth_log is not None and now >= self._truth_next:
            self._write_truth(now)
            self._truth_next = now + 1.0 / self.cfg.truth_rate_hz
        if self._truth_sink is not None and now >= self._sink_next:
            self._truth_sink.publish(
                now,
                self.plant.eta,
                self.plant.nu,
                self.plant.last_d,
                self.disturbance_time(),
                self.vehicle.mode_name(),
                self.vehicle.armed,
            )
            self._sink_next = now + 1.0 / self.cfg.truth_rate_hz

    def _watch_navigation(self, now: float) -> None:
        nav = self.messages.nav
        nav.airborne_t0 = self.airborne_t0
        line = nav.console(now)
        if line is not None:
            print(line, flush=True)

    def _arrival(self, now: float):
        """rec -> the simulation time it arrived at: the kernel's stamp, within [physics time, now];
        now where the link does not stamp or the clock does not say (a test's clock)."""
        at = getattr(self.clock, "at_monotonic", None)
        lo = self.t_phys

        def when(rec: Received) -> float:
            if at is None or rec.arrived_mono_s is None:
                return now
            return min(now, max(lo, at(rec.arrived_mono_s)))

        return when

    def _write_truth(self, now: float) -> None:
        veh = self.vehicle
        plant = self.plant
        self._truth_log.write(
            now, self.disturbance_time(), plant.state, self.mu, plant.last_d, veh.armed, veh.mode_name()
        )

    # ------------------------------------------------------------------ exit
    def summary(self) -> dict:
        return {
            "sim_time_s": round(self.t_phys, 3),
            "received": self.received,
            "faults": dict(self.faults),
            "ignored": dict(self.ignored),
            "sent": {link.name: link.sent for link in self.links},
            "state_finite": self.plant.is_finite(),
            **(
                {"signing": {link.name: link.signing_counters() for link in self.links}}
                if any(link.signing_counters() for link in self.links)
                else {}
            ),
        }

    def print_summary(self, stream=None) -> None:
        print("sitl-plant counters: " + json.dumps(self.summary()), file=stream or sys.stderr, flush=True)
