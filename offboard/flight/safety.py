"""What the companion may command, decided without I/O: every verdict is a value the loop acts on.

    SafetyMonitor(limits)
      .engage_refusal(armed, mode, tracking_mode, arm, takeover) -> str | None   before anything is sent
      .start_refusal(eta_vehicle, start_eta)                      -> str | None   before anything moves
      .clamp_floor(mu_flu, eta)        the vertical command never takes the predicted height below the floor
      .fence_breach(mu_flu, eta, nu)   -> str | None: the vehicle, or where it is heading, leaves the fence
      .stale_verdict(stale_since_s, now_s, heartbeat_s) -> str | None: telemetry stopped, heartbeats alive
      .takeover_verdict(mode, tracking_mode, armed, armed_seen) -> str | None: someone else has the vehicle

flight/watch.py acts on these every period; flight/output.py applies the floor and the fence.

Positions are local ENU metres from home (eta of eq. (1)); commands mu are body FLU, which the
autopilot takes as a velocity setpoint (m/s, rad/s), so "where the command takes the vehicle" is
the position plus the command rotated to the world times a look-ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightspec.vehicle import Geofence
from offboard.frames import vel_body_flu_to_world_enu_m_s


@dataclass(frozen=True)
class SafetyLimits:
    min_altitude_m: float = 0.5  # floor: no command descends below it (a commanded landing excepted)
    safe_altitude_m: float = 2.5  # climb this high before moving sideways when the start is lower
    floor_lookahead_s: float = 1.5  # descent allowed: (height above the floor) / this
    fence_lookahead_s: float = 1.5  # heading out of the fence within this -> hold (braking included)
    geofence: Geofence | None = None
    max_start_distance_m: float = 10.0  # vehicle -> scenario start, checked before anything moves
    stale_limit_s: float = 2.0  # telemetry stale this long while heartbeats arrive -> hold


class SafetyMonitor:
    def __init__(self, limits: SafetyLimits):
        self.limits = limits

    # -- before anything is sent --
    @staticmethod
    def engage_refusal(armed: bool, mode: str, tracking_mode: str, arm: bool, takeover: bool) -> str | None:
        """Refuse a vehicle someone else is flying (armed, or already in the tracking mode) unless
        `takeover`, and a disarmed one unless `arm`: the companion arms nothing on its own."""
        if (armed or mode == tracking_mode) and not takeover:
            state = "armed" if armed else "disarmed"
            return (
                f"the vehicle is already {state} in {mode}: someone else may be flying it; the companion "
                f"did not touch it (pass --takeover to fly it from where it is)"
            )
        if not armed and not arm:
            return (
                "the vehicle is disarmed and --arm was not given: the companion never arms a vehicle "
                "on its own; the vehicle was not touched (pass --arm to let it arm)"
            )
        return None

    def start_refusal(self, eta_vehicle, start_eta) -> str | None:
        """The start must be near (the approach flies straight to it) and inside the fence."""
        lim = self.limits
        eta_vehicle = np.asarray(eta_vehicle, float)
        start = np.asarray(start_eta, float)
        if not np.all(np.isfinite(eta_vehicle)):
            return f"the vehicle's position is not finite ({eta_vehicle.tolist()})"
        distance = float(np.linalg.norm(start[:3] - eta_vehicle[:3]))
        if distance > lim.max_start_distance_m:
            return (
                f"the scenario starts {distance:.1f} m from the vehicle (at {np.round(eta_vehicle[:3], 2).tolist()} m, "
                f"start {np.round(start[:3], 2).tolist()} m), more than --max-start-distance "
                f"{lim.max_start_distance_m:g} m; the vehicle was not moved"
            )
        if start[2] < lim.min_altitude_m:
            return (
                f"the scenario starts at {start[2]:g} m, below the minimum altitude {lim.min_altitude_m:g} m "
                "([safety] min_altitude_m / --min-altitude)"
            )
        fence = lim.geofence
        if fence is not None:
            if not fence.contains(eta_vehicle[:3]):
                return f"the vehicle is outside the geofence ({fence.describe()}); the vehicle was not moved"
            if not fence.contains(start[:3]):
                return f"the scenario's start {start[:3].tolist()} m is outside the geofence ({fence.describe()})"
        return None

    # -- on every setpoint --
    def clamp_floor(
        self, mu_flu, eta, d_hat_z: float = 0.0, damping_z: float = 1.0, vz_measured_m_s: float | None = None
    ) -> np.ndarray:
        """Limit the descent so that height + vz x lookahead stays at the floor (below it: no descent).

        vz is the vertical velocity the command makes in steady state on the controller's model,
        (mu_z + d_hat_z) / damping_z (eq. (4): xi16 nu_z = mu_z + d_z): a controller that cancels
        an upward push with a downward command is not descending, and must not be clamped into
        a climb. That credit needs the push to be real: while the vehicle is measured descending
        faster than the floor allows (`vz_measured_m_s`), an estimated upward push buys nothing
        (an observer chasing an autopilot its model does not hold can estimate one while the
        vehicle falls). And when the measured descent
        would cross the floor within half the look-ahead (twice the rate allowed), the command
        pulls up as fast as the vehicle falls: a vehicle whose response lags the model (dead time,
        acceleration limits) keeps falling after its command stopped descending."""
        mu = np.array(mu_flu, float)
        height_above_m = float(eta[2]) - self.limits.min_altitude_m
        vz_min_m_s = -max(height_above_m, 0.0) / self.limits.floor_lookahead_s
        d_hat_z = float(d_hat_z) if math.isfinite(d_hat_z) else 0.0
        measured = vz_measured_m_s is not None and math.isfinite(vz_measured_m_s)
        if measured and vz_measured_m_s < vz_min_m_s:
            d_hat_z = min(d_hat_z, 0.0)
        mu_z_min = vz_min_m_s * damping_z - d_hat_z
        crossing_soon = measured and height_above_m + vz_measured_m_s * self.limits.floor_lookahead_s / 2 < 0
        if crossing_soon and vz_measured_m_s < 0:
            mu_z_min = max(mu_z_min, -vz_measured_m_s * damping_z - d_hat_z)
        if mu[2] < mu_z_min:
            mu[2] = mu_z_min
        return mu

    def fence_breach(self, mu_flu, eta, nu=None) -> str | None:
        """Outside already, or heading out within the look-ahead at the commanded velocity or at
        the measured one (a vehicle may move faster than its command)."""
        fence = self.limits.geofence
        if fence is None:
            return None
        eta = np.asarray(eta, float)
        if not fence.contains(eta[:3]):
            return f"the vehicle is outside the geofence at {np.round(eta[:3], 2).tolist()} m ({fence.describe()})"
        mu = np.asarray(mu_flu, float)
        t_s = self.limits.fence_lookahead_s
        for what, vel_flu in (("command", mu[:3]), ("velocity", None if nu is None else np.asarray(nu, float)[:3])):
            if vel_flu is None:
                continue
            ahead = eta[:3] + vel_body_flu_to_world_enu_m_s(vel_flu, eta[3]) * t_s
            if not fence.contains(ahead):
                return (
                    f"the {what} {np.round(vel_flu, 2).tolist()} would take the vehicle from "
                    f"{np.round(eta[:3], 2).tolist()} m out of the geofence ({fence.describe()}) "
                    f"within {t_s:g} s"
                )
        return None

    # -- telemetry --
    def stale_verdict(self, stale_since_s: float | None, now_s: float, heartbeat_s: float) -> str | None:
        """Position/attitude silent past the limit while heartbeats keep coming: the link is up but
        the vehicle is blind to us; zero velocity forever is not a plan."""
        if stale_since_s is None or not math.isfinite(heartbeat_s):
            return None
        if now_s - stale_since_s > self.limits.stale_limit_s and heartbeat_s > stale_since_s:
            return (
                f"telemetry stale for {now_s - stale_since_s:.1f} s (--stale-limit "
                f"{self.limits.stale_limit_s:g} s) while heartbeats still arrive"
            )
        return None

    # -- after engaging --
    @staticmethod
    def takeover_verdict(mode: str, tracking_mode: str, armed: bool, armed_seen: bool) -> str | None:
        """The vehicle left the tracking mode, or disarmed after it was seen armed: a pilot or a
        failsafe has it, and the companion must stop commanding at once."""
        if mode != tracking_mode:
            return f"vehicle left {tracking_mode} (now {mode})"
        if armed_seen and not armed:
            return "vehicle disarmed"
        return None
