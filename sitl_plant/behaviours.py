"""What each flight mode does: the vehicle's state -> the model input mu for the next physics step (no I/O).

mu is a velocity reference, the same input the paper identifies:

    idle      motors off (disarmed); in the air the vehicle drops at FALL_SPEED_M_S
    hold      the persona's position -> velocity PI loop (sitl_plant.autopilot) on a held pose
              (POSCTL / AUTO.LOITER / BRAKE / GUIDED zero velocity / failsafe): it rejects the disturbance
    takeoff   hold x, y, yaw; climb at <= climb_speed to the takeoff altitude (after spool-up and ramp)
    land      hold x, y, yaw; descend at land_speed; disarm LAND_DISARM_S after touchdown
    (ArduPilot LOITER without RC: descend at 2.5 m/s, as the real one with its throttle stick low)
    setpoint  the offboard (PX4) or GUIDED (ArduPilot) setpoint: a velocity IS mu
              (mu = [vx, -vy, -vz, -yaw_rate] for BODY_NED, so the vehicle moves its steady-state
              gain times the command forward, as identified), a position goes through the
              position loop.
"""

from __future__ import annotations

from sitl_plant import frames
from sitl_plant.personas import Mode
from sitl_plant.physics import Vec4
from sitl_plant.setpoints import FRAME_BODY_NED, Setpoint

AP_NO_RC_DESCENT_M_S = 2.5  # ArduPilot LOITER without RC: throttle reads low, descends at PILOT_SPEED_DN (2.5 m/s)
FALL_SPEED_M_S = 3.0  # motors off in the air: drop (the kinematic model has no gravity)


def _cap_up(mu: Vec4, up: float) -> Vec4:
    """The take-off handling's upward limit applied to a command."""
    return mu if mu[2] <= up else (mu[0], mu[1], up, mu[3])


class ModeBehaviours:
    """The behaviours of one vehicle (sitl_plant.modes.Vehicle): reads its state, drives its position loop."""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def mu(self, eta: Vec4, h: float) -> tuple[Vec4, bool]:
        """The model input for the next physics step and whether the motors run.

        Sets the vehicle's `from_companion`: whether mu follows a companion's setpoint (which then
        passes through the autopilot response model) or the vehicle's own position loop."""
        v = self.vehicle
        g = v.gain
        if not v.armed:
            return (0.0, 0.0, -FALL_SPEED_M_S * g[2], 0.0), False
        mode, nu, opt, target = v.mode, v.nu, v.opt, v.hold_target
        up = v.takeoff.up_limit(v.now_s, v.on_ground, self._wants_up(eta))
        live = not v.on_ground  # the integrators do not wind up on the ground
        loop = v.loop
        v.from_companion = False
        sp = v.setpoint
        if mode is Mode.OFFBOARD and sp is not None:
            v.from_companion = True
            return _cap_up(self._setpoint_mu(sp, eta, h), up), True
        if mode is Mode.GUIDED and v.guided_sub == "setpoint" and sp is not None:
            if sp.kind == "stop":
                return loop.mu(eta, nu, target, h, max_up=min(loop.max_up_m_s, up), integrate=live), True
            v.from_companion = True
            return _cap_up(self._setpoint_mu(sp, eta, h), up), True
        climb = min(opt.climb_speed_m_s, up)
        if mode is Mode.TAKEOFF:
            t = (target[0], target[1], v.takeoff_alt_m, target[3])
            return loop.mu(eta, nu, t, h, max_up=climb, integrate=live), True
        if mode is Mode.GUIDED and v.guided_sub == "takeoff":
            return loop.mu(eta, nu, target, h, max_up=climb, integrate=live), True
        if mode in (Mode.LAND, Mode.AP_LAND) or (mode in (Mode.RTL, Mode.AP_RTL) and v.rtl_landing):
            t = target if mode in (Mode.LAND, Mode.AP_LAND) else (*v.home_xy, 0.0, target[3])
            return loop.mu(eta, nu, t, h, vz_override=-opt.land_speed_m_s, integrate=live), True
        if mode is Mode.AP_LOITER and not v.on_ground:  # no RC: the throttle stick reads low
            return loop.mu(eta, nu, target, h, vz_override=-AP_NO_RC_DESCENT_M_S, integrate=live), True
        if v.on_ground and not (target[2] > 0.1 and up > 0.0):
            return (0.0, 0.0, 0.0, 0.0), True  # idling on the ground: nothing climbs
        return loop.mu(eta, nu, target, h, max_up=min(loop.max_up_m_s, up), integrate=live), True

    def _wants_up(self, eta: Vec4) -> bool:
        """Does the current mode ask to climb (for the take-off handling)?"""
        v = self.vehicle
        mode, sp = v.mode, v.setpoint
        companion = sp is not None and (mode is Mode.OFFBOARD or (mode is Mode.GUIDED and v.guided_sub == "setpoint"))
        if companion:
            return -sp.xyz_ned[2] > (0.0 if sp.kind == "velocity" else eta[2] + 0.05)
        if mode is Mode.TAKEOFF or (mode is Mode.GUIDED and v.guided_sub == "takeoff"):
            return True
        if mode in (Mode.LAND, Mode.AP_LAND, Mode.RTL, Mode.AP_RTL, Mode.AP_LOITER):
            return False
        return v.hold_target[2] > eta[2] + 0.1

    def _setpoint_mu(self, sp: Setpoint, eta: Vec4, h: float) -> Vec4:
        v = self.vehicle
        loop = v.loop
        x, y, z, psi = eta
        if sp.kind == "position":
            e, n, u = frames.ned_to_enu(*sp.xyz_ned)
            yaw_t = frames.yaw_ned_to_enu(sp.yaw_ned) if sp.yaw_mode == "angle" else psi
            mu = loop.mu(eta, v.nu, (e, n, u, yaw_t), h)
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
            w = v.gain[3] * max(-loop.max_yaw_rate * 2, min(loop.max_yaw_rate * 2, loop.kp_yaw * err))
        return u_l, u_m, -vz, w
