"""The vehicle's state machine: arming, flight modes, setpoints, failsafes (no I/O).

Two personas share one machine: PX4 (default) and ArduPilot Copter (sitl_plant.personas holds
their numbers and how a state shows on the wire). `Vehicle` is the state and its transitions
(commands, mode changes, the timers run after each physics step); it is composed of two parts
it hands itself to: a SetpointStream (sitl_plant.setpoints: the companion's setpoints, the
offboard-loss failsafe and GUID_TIMEOUT) and the ModeBehaviours (sitl_plant.behaviours: what
each mode does, the model input mu once per physics step).

Times are simulation seconds handed in by the caller (`now`), so the machine is
testable without a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_plant import personas
from sitl_plant.autopilot import DisturbanceEstimate, PositionLoop, TakeoffHandling, diagonal_inertia, stopping_point
from sitl_plant.behaviours import AP_NO_RC_DESCENT_M_S, FALL_SPEED_M_S, ModeBehaviours
from sitl_plant.personas import (
    ACCEPTED,
    ARDUPILOT_MODES,
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    CMD_NAV_LAND,
    CMD_NAV_RTL,
    CMD_NAV_TAKEOFF,
    DENIED,
    FAILED,
    FLAG_ARMED,
    FLAG_AUTO,
    FLAG_CUSTOM,
    FLAG_GUIDED,
    FLAG_MANUAL,
    FLAG_STABILIZE,
    FORCE_MAGIC,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    PX4_MANUAL_MAINS,
    PX4_MODES,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_NOTICE,
    SEV_WARNING,
    STATE_ACTIVE,
    STATE_CRITICAL,
    STATE_STANDBY,
    STATE_UNINIT,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Mode,
    Persona,
    px4_custom_mode,
)
from sitl_plant.physics import Vec4
from sitl_plant.setpoints import Setpoint, SetpointStream

# re-exported: the names the vehicle's users have always imported from here
__all__ = [
    "ACCEPTED", "AP_NO_RC_DESCENT_M_S", "ARDUPILOT_MODES", "CMD_ARM_DISARM", "CMD_DO_SET_MODE", "CMD_NAV_LAND",
    "CMD_NAV_RTL", "CMD_NAV_TAKEOFF", "DENIED", "FAILED", "FALL_SPEED_M_S", "FLAG_ARMED", "FLAG_AUTO",
    "FLAG_CUSTOM", "FLAG_GUIDED", "FLAG_MANUAL", "FLAG_STABILIZE", "FORCE_MAGIC", "LANDED_IN_AIR",
    "LANDED_LANDING", "LANDED_ON_GROUND", "LANDED_TAKEOFF", "PX4_MANUAL_MAINS", "PX4_MODES", "SEV_CRITICAL",
    "SEV_INFO", "SEV_NOTICE", "SEV_WARNING", "STATE_ACTIVE", "STATE_CRITICAL", "STATE_STANDBY", "STATE_UNINIT",
    "TEMPORARILY_REJECTED", "UNSUPPORTED", "Mode", "Options", "Persona", "Setpoint", "Vehicle", "px4_custom_mode",
]  # fmt: skip

LAND_DISARM_S = 2.0  # PX4 COM_DISARM_LAND
AP_DISARM_DELAY_S = 10.0  # ArduPilot DISARM_DELAY: landed in LOITER with no throttle -> disarm


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


@dataclass(frozen=True)
class Options:
    persona: Persona = Persona.PX4
    offboard_timeout_s: float = 1.0  # PX4 COM_OF_LOSS_T
    failsafe: str = "rtl"  # PX4 without RC: NAV_RCL_ACT RTL; hold | land | rtl
    guided_timeout_s: float = 3.0  # ArduPilot GUID_TIMEOUT
    takeoff_alt_m: float = 2.5  # PX4 MIS_TAKEOFF_ALT
    climb_speed_m_s: float = 1.5  # PX4 MPC_TKO_SPEED
    land_speed_m_s: float = 0.7  # PX4 MPC_LAND_SPEED
    home_alt_m: float = 488.0  # NAV_TAKEOFF p7 is AMSL on PX4


class Vehicle:
    """Arming, modes, setpoints and failsafes of one simulated autopilot."""

    def __init__(
        self, options: Options, gain: Vec4, eta0: Vec4 = (0.0, 0.0, 0.0, 0.0), xi: tuple[float, ...] | None = None
    ):
        self.opt = options
        self.xi = xi  # for braking distances (M_ii / C_ii); None: hold where the mode changed
        self.px4 = options.persona is Persona.PX4
        inertia = diagonal_inertia(xi)
        self.loop = PositionLoop(gain, inertia)
        self.estimate = DisturbanceEstimate(gain, inertia)  # what the autopilot's own integrators know
        self.takeoff = TakeoffHandling(options.climb_speed_m_s)
        self.gain = gain
        self.armed = False
        self.mode = Mode.LOITER if self.px4 else Mode.STABILIZE
        self.failsafe = False
        self.hold_target: Vec4 = eta0
        self.home_xy = (eta0[0], eta0[1])  # home = where the vehicle was spawned (ENU, m)
        self.takeoff_alt_m = 0.0
        self.guided_sub = "hold"  # ArduPilot GUIDED: hold | takeoff | setpoint
        self.airborne_since_arm = False
        self.ground_since: float | None = None
        self.events: list[tuple[int, str]] = []  # (severity, text) to announce (STATUSTEXT; PX4: EVENT)
        self.changed = False  # mode/arming changed: announce a HEARTBEAT now
        self.from_companion = False  # the last mu() followed a companion's setpoint
        # the physical state as of the last step (ENU pose, FLU body velocities, sim time)
        self.eta: Vec4 = eta0
        self.nu: Vec4 = (0.0, 0.0, 0.0, 0.0)
        self.on_ground = True
        self.now_s = 0.0
        self.rtl_landing = False  # RTL reached home and descends
        self.stream = SetpointStream(self)
        self.behaviours = ModeBehaviours(self)

    @property
    def setpoint(self) -> Setpoint | None:
        """The companion's latest setpoint (the stream's)."""
        return self.stream.setpoint

    # ---------------------------------------------------------------- what the wire sees
    @property
    def custom_mode(self) -> int:
        return personas.custom_mode(self.px4, self.mode)

    @property
    def base_mode(self) -> int:
        return personas.base_mode(self.px4, self.mode, self.armed)

    @property
    def system_status(self) -> int:
        return personas.system_status(self.px4, self.mode, self.armed, self.failsafe, self.on_ground)

    @property
    def landed_state(self) -> int:
        return personas.landed_state(self.mode, self.armed, self.on_ground, self.guided_sub, self.rtl_landing)

    def mode_name(self) -> str:
        return self.mode.value

    # ---------------------------------------------------------------- transitions the parts share
    def say(self, severity: int, text: str) -> None:
        """Queue an announcement (STATUSTEXT; PX4: EVENT)."""
        self.events.append((severity, text[:50]))

    def enter_mode(self, mode: Mode) -> None:
        """Switch to `mode` now (no checks): the position loop restarts on the stopping point."""
        if mode is not self.mode:
            self.changed = True
        self.mode = mode
        self.loop.reset(self.estimate.value)
        self.hold_target = stopping_point(self.eta, self.nu, None if self.on_ground else self.xi)
        self.guided_sub = "hold"
        if mode in (Mode.RTL, Mode.AP_RTL):  # to home (the spawn point) at >= 10 m, then land
            _, _, z, psi = self.eta
            self.rtl_landing = self.on_ground
            self.hold_target = (*self.home_xy, max(z, 10.0) if not self.on_ground else 0.0, psi)

    def hold_here(self) -> None:
        """Hold where the vehicle comes to rest."""
        self.hold_target = stopping_point(self.eta, self.nu, None if self.on_ground else self.xi)
        self.loop.reset(self.estimate.value)

    # ---------------------------------------------------------------- commands
    def command(self, cmd: int, p: tuple[float, ...], now: float) -> int:
        """A COMMAND_LONG/INT that changes the vehicle; returns MAV_RESULT. Params may be NaN."""
        if cmd == CMD_ARM_DISARM:
            return self._arm_disarm(p, now)
        if cmd == CMD_DO_SET_MODE:
            if not _finite(p[0]) or not (int(p[0]) & FLAG_CUSTOM) or not _finite(p[1]):
                return DENIED
            sub = int(p[2]) if _finite(p[2]) else 0
            return self.set_mode_numbers(int(p[1]), sub, now)
        if cmd == CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], now)
        if cmd == CMD_NAV_LAND:
            self.enter_mode(Mode.LAND if self.px4 else Mode.AP_LAND)
            self.failsafe = False
            return ACCEPTED
        if cmd == CMD_NAV_RTL:
            self.enter_mode(Mode.RTL if self.px4 else Mode.AP_RTL)
            return ACCEPTED
        return UNSUPPORTED

    def _arm_disarm(self, p: tuple[float, ...], now: float) -> int:
        if not _finite(p[0]):
            return DENIED
        force = _finite(p[1]) and int(p[1]) == FORCE_MAGIC
        if p[0] >= 0.5:
            if self.armed:
                return ACCEPTED
            if not self.on_ground and not force:
                self.say(SEV_CRITICAL, "Arming denied: not landed")
                return DENIED
            if self.px4 and self.mode is Mode.OFFBOARD and not self.stream.fresh(now, self.opt.offboard_timeout_s):
                self.say(SEV_CRITICAL, "Arming denied: no offboard signal")
                return TEMPORARILY_REJECTED  # as PX4 (OFFBOARD itself was accepted disarmed)
            self.armed = True
            self.changed = True
            self.airborne_since_arm = False
            self.ground_since = None
            self.hold_target = self.eta
            self.loop.reset()
            self.takeoff.arm(now)
            self.say(SEV_INFO, "Armed")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.on_ground and not force:
            self.say(SEV_CRITICAL, "Disarming denied: not landed")
            return DENIED
        self._disarm("Disarmed" + (" (forced)" if force else ""))
        return ACCEPTED

    def _disarm(self, text: str) -> None:
        """Motors off. The mode stays (a landed vehicle still shows LAND), except TAKEOFF."""
        self.armed = False
        self.changed = True
        self.failsafe = False
        self.guided_sub = "hold"
        self.say(SEV_INFO, text)
        if self.mode is Mode.TAKEOFF:
            self.enter_mode(Mode.LOITER)

    def set_mode_numbers(self, main: int, sub: int, now: float) -> int:
        """DO_SET_MODE p2/p3 (PX4: main/sub mode; ArduPilot: p2 = custom mode number)."""
        if self.px4 and main in PX4_MANUAL_MAINS:
            self.say(SEV_CRITICAL, f"{PX4_MANUAL_MAINS[main]} needs RC: denied")
            return TEMPORARILY_REJECTED
        mode = personas.mode_for_numbers(self.px4, main, sub)
        if mode is None:
            return UNSUPPORTED
        return self.set_mode(mode, now)

    def set_mode(self, mode: Mode, now: float) -> int:
        if mode is Mode.OFFBOARD and self.armed and not self.stream.fresh(now, self.opt.offboard_timeout_s):
            # PX4: disarmed, OFFBOARD is accepted without a stream and arming is refused;
            # armed in a failsafe the command is ACCEPTED but the failsafe keeps its mode
            if self.failsafe:
                return ACCEPTED
            self.say(SEV_CRITICAL, "Offboard denied: no setpoint stream")
            return TEMPORARILY_REJECTED
        if mode is Mode.TAKEOFF:
            self.takeoff_alt_m = self.opt.takeoff_alt_m
        if mode is Mode.GUIDED and self.mode is Mode.GUIDED:
            return ACCEPTED
        self.enter_mode(mode)
        self.failsafe = False
        return ACCEPTED

    def _takeoff(self, p7: float, now: float) -> int:
        if not self.armed:
            self.say(SEV_CRITICAL, "Takeoff denied: disarmed")
            return TEMPORARILY_REJECTED
        alt = personas.takeoff_altitude_m(self.px4, p7, self.opt.takeoff_alt_m, self.opt.home_alt_m)
        if not (0.0 < alt <= 1000.0):
            return DENIED
        if self.px4:
            self.enter_mode(Mode.TAKEOFF)
            self.failsafe = False
            self.takeoff_alt_m = alt
            return ACCEPTED
        if self.mode is not Mode.GUIDED or not self.on_ground:
            return TEMPORARILY_REJECTED if self.mode is not Mode.GUIDED else DENIED
        self.guided_sub = "takeoff"
        self.takeoff_alt_m = alt
        x, y, _, psi = self.eta
        self.hold_target = (x, y, alt, psi)
        self.loop.reset()
        return ACCEPTED

    # ---------------------------------------------------------------- setpoints
    def setpoint_message(
        self,
        frame: int,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
        now: float,
    ) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED; returns None if taken, else the fault/ignore kind."""
        return self.stream.take(frame, type_mask, pos, vel, yaw, yaw_rate, now)

    # ---------------------------------------------------------------- time
    def update(
        self, now: float, eta: Vec4, on_ground: bool, nu: Vec4 = (0.0, 0.0, 0.0, 0.0), mu: Vec4 | None = None
    ) -> None:
        """Timeouts and landing logic; call after every physics step (mu: the command that drove it)."""
        h = now - self.now_s
        self.now_s = now
        self.eta = eta
        self.nu = nu
        self.on_ground = on_ground
        if mu is not None and h > 0.0:
            self.estimate.update(nu, mu, h, on_ground or not self.armed)
        if on_ground:
            self.takeoff.landed()
        if self.armed and not on_ground:
            self.airborne_since_arm = True
        self.stream.check_loss(now)
        if self.mode is Mode.TAKEOFF and self.armed and eta[2] >= self.takeoff_alt_m - 0.1:
            self.say(SEV_INFO, "Takeoff complete, holding")
            x, y, _, psi = self.hold_target
            self.enter_mode(Mode.LOITER)
            self.hold_target = (x, y, self.takeoff_alt_m, psi)  # hold the takeoff altitude itself
        if self.mode is Mode.GUIDED and self.guided_sub == "takeoff" and eta[2] >= self.takeoff_alt_m - 0.1:
            self.guided_sub = "hold"
            self.hold_target = (self.hold_target[0], self.hold_target[1], self.takeoff_alt_m, self.hold_target[3])
        if self.mode in (Mode.RTL, Mode.AP_RTL) and not self.rtl_landing:
            if math.hypot(eta[0] - self.home_xy[0], eta[1] - self.home_xy[1]) < 0.3:
                self.rtl_landing = True
        if self.armed and on_ground and self.airborne_since_arm:
            if self.ground_since is None:
                self.ground_since = now
                self.say(SEV_INFO, "Landing detected")
            elif now - self.ground_since >= (AP_DISARM_DELAY_S if self.mode is Mode.AP_LOITER else LAND_DISARM_S):
                self._disarm("Disarmed by landing")
        elif not on_ground:
            self.ground_since = None

    # ---------------------------------------------------------------- mu
    def mu(self, eta: Vec4, h: float, nu: Vec4 | None = None) -> tuple[Vec4, bool]:
        """The model input for the next physics step and whether the motors run.

        `from_companion` tells whether it follows a companion's setpoint (which then passes
        through the autopilot response model) or the vehicle's own position loop."""
        self.eta = eta
        if nu is not None:
            self.nu = nu
        return self.behaviours.mu(eta, h)
