"""The vehicle's state machine: arming, flight modes, setpoints, failsafes (no I/O).

Two personas share one machine: PX4 (default) and ArduPilot Copter. What each mode
*does* is a behaviour that turns the state into the model input mu (velocity
references, the same input the paper identifies) once per physics step:

    idle      motors off (disarmed); in the air the vehicle drops at FALL_SPEED_M_S
    hold      the persona's position -> velocity PI loop (sitl_plant.autopilot) on a held pose
              (POSCTL / AUTO.LOITER / BRAKE / GUIDED zero velocity / failsafe): it rejects the disturbance
    takeoff   hold x, y, yaw; climb at <= climb_speed to the takeoff altitude (after spool-up and ramp)
    land      hold x, y, yaw; descend at land_speed; disarm LAND_DISARM_S after touchdown
    (ArduPilot LOITER without RC: descend at 2.5 m/s, as the real one with its throttle stick low)
    setpoint  the offboard (PX4) or GUIDED (ArduPilot) setpoint: a velocity IS mu
              (mu = [vx, -vy, -vz, -yaw_rate] for BODY_NED, so the M100 moves 1.68x
              the command forward in steady state, as identified), a position goes
              through the position loop.

Times are simulation seconds handed in by the caller (`now`), so the machine is
testable without a clock.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from sitl_plant import frames
from sitl_plant.autopilot import DisturbanceEstimate, PositionLoop, TakeoffHandling, diagonal_inertia
from sitl_plant.physics import Vec4

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_CMD
CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_RTL = 21, 22, 20
CMD_DO_SET_MODE, CMD_ARM_DISARM = 176, 400
FORCE_MAGIC = 21196
# MAV_STATE
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL = 0, 3, 4, 5
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_MODE_FLAG
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 4, 8, 16, 64, 128
# MAV_FRAME
FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
# POSITION_TARGET_TYPEMASK ignore bits
IGNORE_POS, IGNORE_VEL, IGNORE_ACC, IGNORE_YAW, IGNORE_YAW_RATE = 0x7, 0x38, 0x1C0, 1024, 2048
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

LAND_DISARM_S = 2.0  # PX4 COM_DISARM_LAND
AP_DISARM_DELAY_S = 10.0  # ArduPilot DISARM_DELAY: landed in LOITER with no throttle -> disarm
AP_NO_RC_DESCENT_M_S = 2.5  # ArduPilot LOITER without RC: throttle reads low, descends at PILOT_SPEED_DN (2.5 m/s)
FALL_SPEED_M_S = 3.0  # motors off in the air: drop (the kinematic model has no gravity)
MAX_ABS_VEL_M_S = 20.0  # setpoint sanity bounds: beyond these a value is "absurd"
MAX_ABS_YAW_RATE = 10.0
MAX_ABS_POS_M = 10000.0


class Persona(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Mode(enum.Enum):
    POSCTL = "POSCTL"
    OFFBOARD = "OFFBOARD"
    LOITER = "AUTO.LOITER"
    TAKEOFF = "AUTO.TAKEOFF"
    LAND = "AUTO.LAND"
    RTL = "AUTO.RTL"
    STABILIZE = "STABILIZE"  # ArduPilot
    GUIDED = "GUIDED"
    AP_LOITER = "LOITER"
    AP_RTL = "RTL"
    AP_LAND = "LAND"
    AP_BRAKE = "BRAKE"


PX4_MODES = {
    Mode.POSCTL: (3, 0),
    Mode.OFFBOARD: (6, 0),
    Mode.TAKEOFF: (4, 2),
    Mode.LOITER: (4, 3),
    Mode.RTL: (4, 5),
    Mode.LAND: (4, 6),
}
PX4_MANUAL_MAINS = {1: "MANUAL", 2: "ALTCTL", 5: "ACRO", 7: "STABILIZED", 8: "RATTITUDE"}
ARDUPILOT_MODES = {
    Mode.STABILIZE: 0,
    Mode.GUIDED: 4,
    Mode.AP_LOITER: 5,
    Mode.AP_RTL: 6,
    Mode.AP_LAND: 9,
    Mode.AP_BRAKE: 17,
}


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4 custom_mode packing: main << 16 | sub << 24."""
    return (main << 16) | (sub << 24)


def _cap_up(mu: Vec4, up: float) -> Vec4:
    """The take-off handling's upward limit applied to a command."""
    return mu if mu[2] <= up else (mu[0], mu[1], up, mu[3])


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


@dataclass(frozen=True)
class Options:
    persona: Persona = Persona.PX4
    offboard_timeout_s: float = 1.0  # PX4 COM_OF_LOSS_T
    failsafe: str = "rtl"  # PX4 without RC: NAV_RCL_ACT RTL (measured); hold | land | rtl
    guided_timeout_s: float = 3.0  # ArduPilot GUID_TIMEOUT
    takeoff_alt_m: float = 2.5  # PX4 MIS_TAKEOFF_ALT
    climb_speed_m_s: float = 1.5  # PX4 MPC_TKO_SPEED
    land_speed_m_s: float = 0.7  # PX4 MPC_LAND_SPEED
    home_alt_m: float = 488.0  # NAV_TAKEOFF p7 is AMSL on PX4


@dataclass(frozen=True)
class Setpoint:
    """A validated SET_POSITION_TARGET_LOCAL_NED, kept in MAVLink's frames."""

    kind: str  # "velocity" | "position" | "stop"
    frame: int
    xyz_ned: tuple[float, float, float]  # velocity (m/s) or position (m)
    yaw_mode: str  # "rate" | "angle" | "hold"
    yaw_ned: float  # rad/s for rate, rad for angle
    received_s: float


class Vehicle:
    """Arming, modes, setpoints and failsafes of one simulated autopilot."""

    def __init__(
        self, options: Options, gain: Vec4, eta0: Vec4 = (0.0, 0.0, 0.0, 0.0), xi: tuple[float, ...] | None = None
    ):
        self.opt = options
        self.xi = xi  # for braking distances (M_ii / C_ii); None: hold where the mode changed
        self._nu: Vec4 = (0.0, 0.0, 0.0, 0.0)
        self.px4 = options.persona is Persona.PX4
        inertia = diagonal_inertia(xi)
        self.loop = PositionLoop(gain, inertia)
        self.estimate = DisturbanceEstimate(gain, inertia)  # what the autopilot's own integrators know
        self.takeoff = TakeoffHandling(options.climb_speed_m_s)
        self._now = 0.0
        self.gain = gain
        self.armed = False
        self.mode = Mode.LOITER if self.px4 else Mode.STABILIZE
        self.failsafe = False
        self.setpoint: Setpoint | None = None
        self.hold_target: Vec4 = eta0
        self.home_xy = (eta0[0], eta0[1])  # home = where the vehicle was spawned (ENU, m)
        self.takeoff_alt_m = 0.0
        self.guided_sub = "hold"  # ArduPilot GUIDED: hold | takeoff | setpoint
        self.airborne_since_arm = False
        self.ground_since: float | None = None
        self.events: list[tuple[int, str]] = []  # (severity, text) to announce (STATUSTEXT; PX4: EVENT)
        self.changed = False  # mode/arming changed: announce a HEARTBEAT now
        self._eta: Vec4 = eta0
        self._on_ground = True
        self._rtl_landing = False
        self.from_companion = False  # the last mu() followed a companion's setpoint

    # ---------------------------------------------------------------- what the wire sees
    @property
    def custom_mode(self) -> int:
        if self.px4:
            return px4_custom_mode(*PX4_MODES[self.mode])
        return ARDUPILOT_MODES[self.mode]

    @property
    def base_mode(self) -> int:
        if self.px4 and self.mode is Mode.OFFBOARD:  # measured on PX4: 145 armed, 1 disarmed
            return FLAG_CUSTOM | (FLAG_STABILIZE | FLAG_ARMED if self.armed else 0)
        flags = FLAG_CUSTOM | FLAG_STABILIZE
        if self.mode in (Mode.POSCTL, Mode.STABILIZE, Mode.AP_LOITER):
            flags |= FLAG_MANUAL
        if self.mode not in (Mode.STABILIZE,):
            flags |= FLAG_GUIDED
        if self.mode in (
            Mode.OFFBOARD,
            Mode.LOITER,
            Mode.TAKEOFF,
            Mode.LAND,
            Mode.RTL,
            Mode.GUIDED,
            Mode.AP_RTL,
            Mode.AP_LAND,
            Mode.AP_BRAKE,
        ):
            flags |= FLAG_AUTO
        if self.armed:
            flags |= FLAG_ARMED
        return flags

    @property
    def system_status(self) -> int:
        if self.failsafe:
            return STATE_CRITICAL
        if self.px4 and self.mode is Mode.OFFBOARD and not self.armed:
            return STATE_UNINIT  # measured on PX4, disarmed in OFFBOARD
        return STATE_ACTIVE if (self.armed or not self._on_ground) else STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if self._on_ground:
            takeoff = self.armed and (self.mode is Mode.TAKEOFF or self.guided_sub == "takeoff")
            return LANDED_TAKEOFF if takeoff else LANDED_ON_GROUND
        if self.mode in (Mode.LAND, Mode.AP_LAND) or (self.mode in (Mode.RTL, Mode.AP_RTL) and self._rtl_landing):
            return LANDED_LANDING
        if self.mode is Mode.TAKEOFF or (self.mode is Mode.GUIDED and self.guided_sub == "takeoff"):
            return LANDED_TAKEOFF
        return LANDED_IN_AIR

    def mode_name(self) -> str:
        return self.mode.value

    # ---------------------------------------------------------------- helpers
    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text[:50]))

    def _stopping_point(self) -> Vec4:
        """Where the vehicle comes to rest if its command went to zero now: p + v M_ii/C_ii per axis.

        Holding there (rather than where the mode changed) brakes without swinging back."""
        x, y, z, psi = self._eta
        u_l, u_m, u_n, w = self._nu
        xi = self.xi
        if xi is None or self._on_ground:
            return x, y, z, psi
        de, dn = frames.body_flu_to_enu(u_l * xi[0] / xi[9], u_m * xi[2] / xi[13], psi)
        return x + de, y + dn, z + u_n * xi[4] / xi[15], psi + w * xi[8] / xi[18]

    def _set_mode(self, mode: Mode) -> None:
        if mode is not self.mode:
            self.changed = True
        self.mode = mode
        self.loop.reset(self.estimate.value)
        self.hold_target = self._stopping_point()
        self.guided_sub = "hold"
        if mode in (Mode.RTL, Mode.AP_RTL):  # to home (the spawn point) at >= 10 m, then land
            _, _, z, psi = self._eta
            self._rtl_landing = self._on_ground
            self.hold_target = (*self.home_xy, max(z, 10.0) if not self._on_ground else 0.0, psi)

    def _fresh_setpoint(self, now: float, timeout: float) -> bool:
        return self.setpoint is not None and now - self.setpoint.received_s <= timeout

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
            self._set_mode(Mode.LAND if self.px4 else Mode.AP_LAND)
            self.failsafe = False
            return ACCEPTED
        if cmd == CMD_NAV_RTL:
            self._set_mode(Mode.RTL if self.px4 else Mode.AP_RTL)
            return ACCEPTED
        return UNSUPPORTED

    def _arm_disarm(self, p: tuple[float, ...], now: float) -> int:
        if not _finite(p[0]):
            return DENIED
        force = _finite(p[1]) and int(p[1]) == FORCE_MAGIC
        if p[0] >= 0.5:
            if self.armed:
                return ACCEPTED
            if not self._on_ground and not force:
                self._say(SEV_CRITICAL, "Arming denied: not landed")
                return DENIED
            if self.px4 and self.mode is Mode.OFFBOARD and not self._fresh_setpoint(now, self.opt.offboard_timeout_s):
                self._say(SEV_CRITICAL, "Arming denied: no offboard signal")
                return TEMPORARILY_REJECTED  # measured on PX4 (OFFBOARD itself was accepted disarmed)
            self.armed = True
            self.changed = True
            self.airborne_since_arm = False
            self.ground_since = None
            self.hold_target = self._eta
            self.loop.reset()
            self.takeoff.arm(now)
            self._say(SEV_INFO, "Armed")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self._on_ground and not force:
            self._say(SEV_CRITICAL, "Disarming denied: not landed")
            return DENIED
        self._disarm("Disarmed" + (" (forced)" if force else ""))
        return ACCEPTED

    def _disarm(self, text: str) -> None:
        """Motors off. The mode stays (a landed vehicle still shows LAND), except TAKEOFF."""
        self.armed = False
        self.changed = True
        self.failsafe = False
        self.guided_sub = "hold"
        self._say(SEV_INFO, text)
        if self.mode is Mode.TAKEOFF:
            self._set_mode(Mode.LOITER)

    def set_mode_numbers(self, main: int, sub: int, now: float) -> int:
        """DO_SET_MODE p2/p3 (PX4: main/sub mode; ArduPilot: p2 = custom mode number)."""
        if self.px4:
            if main in PX4_MANUAL_MAINS:
                self._say(SEV_CRITICAL, f"{PX4_MANUAL_MAINS[main]} needs RC: denied")
                return TEMPORARILY_REJECTED
            wanted = {
                (3, None): Mode.POSCTL,
                (6, None): Mode.OFFBOARD,
                (4, 2): Mode.TAKEOFF,
                (4, 3): Mode.LOITER,
                (4, 5): Mode.RTL,
                (4, 6): Mode.LAND,
            }
            mode = wanted.get((main, None)) or wanted.get((main, sub))
        else:
            mode = {v: k for k, v in ARDUPILOT_MODES.items()}.get(main)
        if mode is None:
            return UNSUPPORTED
        return self.set_mode(mode, now)

    def set_mode(self, mode: Mode, now: float) -> int:
        if mode is Mode.OFFBOARD and self.armed and not self._fresh_setpoint(now, self.opt.offboard_timeout_s):
            # PX4 (measured): disarmed, OFFBOARD is accepted without a stream and arming is refused;
            # armed in a failsafe the command is ACCEPTED but the failsafe keeps its mode
            if self.failsafe:
                return ACCEPTED
            self._say(SEV_CRITICAL, "Offboard denied: no setpoint stream")
            return TEMPORARILY_REJECTED
        if mode is Mode.TAKEOFF:
            self.takeoff_alt_m = self.opt.takeoff_alt_m
        if mode is Mode.GUIDED and self.mode is Mode.GUIDED:
            return ACCEPTED
        self._set_mode(mode)
        self.failsafe = False
        return ACCEPTED

    def _takeoff(self, p7: float, now: float) -> int:
        if not self.armed:
            self._say(SEV_CRITICAL, "Takeoff denied: disarmed")
            return TEMPORARILY_REJECTED
        alt = self.opt.takeoff_alt_m
        if _finite(p7):
            if self.px4:  # PX4: AMSL; a value below home is taken as relative (documented)
                alt = p7 - self.opt.home_alt_m if p7 >= self.opt.home_alt_m else p7
            else:  # ArduPilot: relative to home
                alt = p7
        if not (0.0 < alt <= 1000.0):
            return DENIED
        if self.px4:
            self._set_mode(Mode.TAKEOFF)
            self.failsafe = False
            self.takeoff_alt_m = alt
            return ACCEPTED
        if self.mode is not Mode.GUIDED or not self._on_ground:
            return TEMPORARILY_REJECTED if self.mode is not Mode.GUIDED else DENIED
        self.guided_sub = "takeoff"
        self.takeoff_alt_m = alt
        x, y, _, psi = self._eta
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
        if self.px4:
            if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
                return "bad_frame"
        else:
            if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
                if self.mode is Mode.GUIDED and self.guided_sub == "setpoint":
                    self.setpoint = Setpoint("stop", FRAME_LOCAL_NED, (0.0, 0.0, 0.0), "hold", 0.0, now)
                    self._hold_here()
                return "bad_frame"
        use_vel = not (type_mask & IGNORE_VEL)
        use_pos = not (type_mask & IGNORE_POS)
        if use_pos:
            kind, xyz, limit = "position", pos, MAX_ABS_POS_M
        elif use_vel:
            kind, xyz, limit = "velocity", vel, MAX_ABS_VEL_M_S
        else:
            return "bad_type_mask"
        if not (type_mask & IGNORE_YAW):
            yaw_mode, yaw_value, yaw_limit = "angle", yaw, 4 * math.pi
        elif not (type_mask & IGNORE_YAW_RATE):
            yaw_mode, yaw_value, yaw_limit = "rate", yaw_rate, MAX_ABS_YAW_RATE
        else:
            yaw_mode, yaw_value, yaw_limit = "hold", 0.0, 1.0
        if not _finite(*xyz, yaw_value):
            return "nan_setpoint"
        if max(abs(v) for v in xyz) > limit or abs(yaw_value) > yaw_limit:
            return "absurd_setpoint"
        if not self.px4:
            if self.mode is not Mode.GUIDED:
                return "ignored_not_guided"
            if self._on_ground or not self.armed:
                return "ignored_landed"
            if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED) and kind == "position":
                x, y, z, psi_enu = self._eta
                dn, de = frames.body_ned_to_local_ned(xyz[0], xyz[1], frames.yaw_enu_to_ned(psi_enu))
                n0, e0, d0 = frames.enu_to_ned(x, y, z)
                xyz, frame = (n0 + dn, e0 + de, d0 + xyz[2]), FRAME_LOCAL_NED
            elif frame == FRAME_LOCAL_OFFSET_NED:
                frame = FRAME_LOCAL_NED if kind == "velocity" else frame
            elif frame == FRAME_BODY_OFFSET_NED:
                frame = FRAME_BODY_NED
        if kind == "position" and frame == FRAME_BODY_NED:
            return "bad_type_mask"  # PX4: body-frame positions are not supported
        if (
            not self.px4
            and kind == "velocity"
            and not any(xyz)
            and (yaw_mode == "hold" or (yaw_mode == "rate" and yaw_value == 0.0))
        ):
            # ArduPilot GUIDED integrates a velocity target into a position target: zero velocity
            # holds where the vehicle stops, against the disturbance (a hand-back hold)
            if self.setpoint is None or self.setpoint.kind != "stop" or self.guided_sub != "setpoint":
                self._hold_here()
            self.setpoint = Setpoint("stop", FRAME_LOCAL_NED, (0.0, 0.0, 0.0), "hold", 0.0, now)
            self.guided_sub = "setpoint"
            return None
        if yaw_mode == "hold":
            yaw_value = frames.yaw_enu_to_ned(self._eta[3])
            yaw_mode = "angle"
        new = Setpoint(kind, frame, tuple(float(v) for v in xyz), yaw_mode, float(yaw_value), now)
        if kind == "position" and (self.setpoint is None or self.setpoint.kind != "position"):
            self.loop.reset()
        self.setpoint = new
        if not self.px4:
            self.guided_sub = "setpoint"
        return None

    def _hold_here(self) -> None:
        self.hold_target = self._stopping_point()
        self.loop.reset(self.estimate.value)

    # ---------------------------------------------------------------- time
    def update(
        self, now: float, eta: Vec4, on_ground: bool, nu: Vec4 = (0.0, 0.0, 0.0, 0.0), mu: Vec4 | None = None
    ) -> None:
        """Timeouts and landing logic; call after every physics step (mu: the command that drove it)."""
        h = now - self._now
        self._now = now
        self._eta = eta
        self._nu = nu
        self._on_ground = on_ground
        if mu is not None and h > 0.0:
            self.estimate.update(nu, mu, h, on_ground or not self.armed)
        if on_ground:
            self.takeoff.landed()
        if self.armed and not on_ground:
            self.airborne_since_arm = True
        if (
            self.px4
            and self.armed
            and self.mode is Mode.OFFBOARD
            and not self._fresh_setpoint(now, self.opt.offboard_timeout_s)
        ):
            action = self.opt.failsafe
            self._set_mode({"land": Mode.LAND, "rtl": Mode.RTL}.get(action, Mode.LOITER))
            self.failsafe = True
            self._say(
                SEV_CRITICAL,
                "Failsafe: offboard lost, " + {"land": "landing", "rtl": "returning"}.get(action, "holding position"),
            )
        if (
            not self.px4
            and self.mode is Mode.GUIDED
            and self.guided_sub == "setpoint"
            and self.setpoint is not None
            and self.setpoint.kind == "velocity"
            and now - self.setpoint.received_s > self.opt.guided_timeout_s
        ):
            self._say(SEV_WARNING, "GUIDED: setpoint timeout, stopping")
            self.setpoint = None
            self.guided_sub = "hold"
            self._hold_here()
        if self.mode is Mode.TAKEOFF and self.armed and eta[2] >= self.takeoff_alt_m - 0.1:
            self._say(SEV_INFO, "Takeoff complete, holding")
            x, y, _, psi = self.hold_target
            self._set_mode(Mode.LOITER)
            self.hold_target = (x, y, self.takeoff_alt_m, psi)  # hold the takeoff altitude itself
        if self.mode is Mode.GUIDED and self.guided_sub == "takeoff" and eta[2] >= self.takeoff_alt_m - 0.1:
            self.guided_sub = "hold"
            self.hold_target = (self.hold_target[0], self.hold_target[1], self.takeoff_alt_m, self.hold_target[3])
        if self.mode in (Mode.RTL, Mode.AP_RTL) and not self._rtl_landing:
            if math.hypot(eta[0] - self.home_xy[0], eta[1] - self.home_xy[1]) < 0.3:
                self._rtl_landing = True
        if self.armed and on_ground and self.airborne_since_arm:
            if self.ground_since is None:
                self.ground_since = now
                self._say(SEV_INFO, "Landing detected")
            elif now - self.ground_since >= (AP_DISARM_DELAY_S if self.mode is Mode.AP_LOITER else LAND_DISARM_S):
                self._disarm("Disarmed by landing")
        elif not on_ground:
            self.ground_since = None

    # ---------------------------------------------------------------- mu
    def mu(self, eta: Vec4, h: float, nu: Vec4 | None = None) -> tuple[Vec4, bool]:
        """The model input for the next physics step and whether the motors run.

        `from_companion` tells whether it follows a companion's setpoint (which then passes
        through the autopilot response model) or the vehicle's own position loop."""
        self._eta = eta
        if nu is not None:
            self._nu = nu
        g = self.gain
        if not self.armed:
            return (0.0, 0.0, -FALL_SPEED_M_S * g[2], 0.0), False
        mode = self.mode
        up = self.takeoff.up_limit(self._now, self._on_ground, self._wants_up(eta))
        live = not self._on_ground  # the integrators do not wind up on the ground
        loop = self.loop
        self.from_companion = False
        if mode is Mode.OFFBOARD and self.setpoint is not None:
            self.from_companion = True
            return _cap_up(self._setpoint_mu(self.setpoint, eta, h), up), True
        if mode is Mode.GUIDED and self.guided_sub == "setpoint" and self.setpoint is not None:
            if self.setpoint.kind == "stop":
                return loop.mu(
                    eta, self._nu, self.hold_target, h, max_up=min(loop.max_up_m_s, up), integrate=live
                ), True
            self.from_companion = True
            return _cap_up(self._setpoint_mu(self.setpoint, eta, h), up), True
        climb = min(self.opt.climb_speed_m_s, up)
        if mode is Mode.TAKEOFF:
            t = self.hold_target
            return loop.mu(eta, self._nu, (t[0], t[1], self.takeoff_alt_m, t[3]), h, max_up=climb, integrate=live), True
        if mode is Mode.GUIDED and self.guided_sub == "takeoff":
            return loop.mu(eta, self._nu, self.hold_target, h, max_up=climb, integrate=live), True
        if mode in (Mode.LAND, Mode.AP_LAND) or (mode in (Mode.RTL, Mode.AP_RTL) and self._rtl_landing):
            t = self.hold_target if mode in (Mode.LAND, Mode.AP_LAND) else (*self.home_xy, 0.0, self.hold_target[3])
            return loop.mu(eta, self._nu, t, h, vz_override=-self.opt.land_speed_m_s, integrate=live), True
        if mode is Mode.AP_LOITER and not self._on_ground:  # no RC: the throttle stick reads low
            return loop.mu(eta, self._nu, self.hold_target, h, vz_override=-AP_NO_RC_DESCENT_M_S, integrate=live), True
        if self._on_ground and not (self.hold_target[2] > 0.1 and up > 0.0):
            return (0.0, 0.0, 0.0, 0.0), True  # idling on the ground: nothing climbs
        return loop.mu(eta, self._nu, self.hold_target, h, max_up=min(loop.max_up_m_s, up), integrate=live), True

    def _wants_up(self, eta: Vec4) -> bool:
        """Does the current mode ask to climb (for the take-off handling)?"""
        mode, sp = self.mode, self.setpoint
        companion = sp is not None and (
            mode is Mode.OFFBOARD or (mode is Mode.GUIDED and self.guided_sub == "setpoint")
        )
        if companion:
            return -sp.xyz_ned[2] > (0.0 if sp.kind == "velocity" else eta[2] + 0.05)
        if mode is Mode.TAKEOFF or (mode is Mode.GUIDED and self.guided_sub == "takeoff"):
            return True
        if mode in (Mode.LAND, Mode.AP_LAND, Mode.RTL, Mode.AP_RTL, Mode.AP_LOITER):
            return False
        return self.hold_target[2] > eta[2] + 0.1

    def _setpoint_mu(self, sp: Setpoint, eta: Vec4, h: float) -> Vec4:
        x, y, z, psi = eta
        if sp.kind == "position":
            e, n, u = frames.ned_to_enu(*sp.xyz_ned)
            yaw_t = frames.yaw_ned_to_enu(sp.yaw_ned) if sp.yaw_mode == "angle" else psi
            mu = self.loop.mu(eta, self._nu, (e, n, u, yaw_t), h)
            if sp.yaw_mode == "rate":
                mu = (mu[0], mu[1], mu[2], -sp.yaw_ned)
            return mu
        vx, vy, vz = sp.xyz_ned
        if sp.frame == FRAME_BODY_NED:
            u_l, u_m = vx, -vy  # FRD x/y -> FLU, yaw-only body frame
        else:
            v_e, v_n, _ = frames.ned_to_enu(vx, vy, vz)
            u_l, u_m = frames.enu_to_body_flu(v_e, v_n, psi)
        if sp.yaw_mode == "rate":
            w = -sp.yaw_ned
        else:
            err = frames.wrap_pi(frames.yaw_ned_to_enu(sp.yaw_ned) - psi)
            w = self.gain[3] * max(-self.loop.max_yaw_rate * 2, min(self.loop.max_yaw_rate * 2, self.loop.kp_yaw * err))
        return u_l, u_m, -vz, w
