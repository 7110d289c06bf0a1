"""The vehicle's navigation reports and the `--gps-loss-at` fault (no I/O).

`Navigation` answers what the estimator and the GPS report now: GPS_RAW_INT (both personas),
ESTIMATOR_STATUS (PX4) and EKF_STATUS_REPORT (ArduPilot), and the offset a dead-reckoning estimate
has drifted by. Healthy: a 3D fix, every position flag set, PX4's accuracy 0.3 m. With a GPS loss
`at_s` seconds of simulation time after lift-off (for `for_s`, or for good) it does what the real
autopilots do: GPS_RAW_INT says fix 0 at once, the estimator keeps its position flags while it
dead-reckons (PX4: DEAD_RECKONING_S, its EKF2_NOAID_TOUT, its accuracy growing; ArduPilot:
AP_DEAD_RECKONING_S) and then clears them (PX4: POS_HORIZ_REL/ABS and VEL_HORIZ; ArduPilot: every
horizontal flag, its test ratios unchanged); the
reported position drifts by half a constant acceleration error times t squared. The GPS back, the
estimate snaps back to the truth.
"""

from __future__ import annotations

import math

from sitl_plant.endpoint import mavlink

M = mavlink
PX4_FLAGS_GROUND = 1023  # as PX4 SIH reports with a GPS fix, on the ground
PX4_FLAGS_OK = 895  # ... and in the air (CONST_POS_MODE clear)
PX4_FLAGS_NO_POSITION = PX4_FLAGS_OK & ~(2 | 8 | 16)  # VEL_HORIZ, POS_HORIZ_REL, POS_HORIZ_ABS cleared
AP_FLAGS_OK = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512  # as ArduCopter reports a healthy EKF
AP_FLAGS_NO_POSITION = 1 | 4 | 32  # as ArduCopter 4.7 SITL reports 7 s after its GPS went: horizontal all gone
DEAD_RECKONING_S = 5.0  # PX4 (EKF2_NOAID_TOUT)
AP_DEAD_RECKONING_S = 7.0  # ArduCopter SITL, measured
ACCURACY_M = 0.3  # PX4's pos_horiz_accuracy with a fix
ACCURACY_GROWTH_M_S = 0.3  # ... and how it grows while dead reckoning
DRIFT_ACCEL_M_S2 = (0.25, 0.15)  # the dead-reckoning error's acceleration (north, east)


class Navigation:
    def __init__(self, px4: bool, loss_at_s: float | None = None, loss_for_s: float | None = None):
        self.px4 = px4
        self.loss_at_s = loss_at_s
        self.loss_for_s = loss_for_s
        self.airborne_t0: float | None = None  # the loop's lift-off time
        self.announced = False

    def lost_for(self, now: float) -> float | None:
        """Seconds since the GPS was lost, or None while it has a fix."""
        if self.loss_at_s is None or self.airborne_t0 is None:
            return None
        dt = now - (self.airborne_t0 + self.loss_at_s)
        if dt < 0 or (self.loss_for_s is not None and dt >= self.loss_for_s):
            return None
        return dt

    def drift_ne(self, now: float) -> tuple[float, float]:
        dt = self.lost_for(now)
        if dt is None:
            return 0.0, 0.0
        return 0.5 * DRIFT_ACCEL_M_S2[0] * dt * dt, 0.5 * DRIFT_ACCEL_M_S2[1] * dt * dt

    def gps_raw_int(self, now: float, lat_e7: int, lon_e7: int, alt_mm: int):
        lost = self.lost_for(now) is not None
        fix, sats, eph, h_acc = (0, 0, 65535, 0) if lost else (3, 10, 70, 500)
        return M.MAVLink_gps_raw_int_message(
            int(now * 1e6), fix, lat_e7, lon_e7, alt_mm, eph, eph, 0, 65535, sats, 0, h_acc, h_acc, 0, 0, 0
        )

    def estimator_status(self, now: float):
        dt = self.lost_for(now)
        ok = PX4_FLAGS_GROUND if self.airborne_t0 is None else PX4_FLAGS_OK
        flags = ok if dt is None or dt < DEAD_RECKONING_S else PX4_FLAGS_NO_POSITION
        acc = ACCURACY_M + (0.0 if dt is None else ACCURACY_GROWTH_M_S * dt)
        return M.MAVLink_estimator_status_message(int(now * 1e6), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, acc, 0.1)

    def ekf_status_report(self, now: float):
        dt = self.lost_for(now)
        flags = AP_FLAGS_OK if dt is None or dt < AP_DEAD_RECKONING_S else AP_FLAGS_NO_POSITION
        # the test ratios stay where they were: without GPS there is nothing to test (as measured)
        return M.MAVLink_ekf_status_report_message(flags, 0.0, 0.0, 0.0, 0.02, 0.0)

    def console(self, now: float) -> str | None:
        """A line for the plant's console when the GPS is lost (once), with the simulation time."""
        if self.announced or self.lost_for(now) is None:
            return None
        self.announced = True
        t_loss = self.airborne_t0 + self.loss_at_s
        return f"sitl-plant gps: lost at t={t_loss:.3f} s (sim), {self.loss_at_s:g} s after lift-off: GPS_RAW_INT fix 0"


def valid_loss(at_s: float | None, for_s: float | None) -> str | None:
    if at_s is not None and not (math.isfinite(at_s) and at_s >= 0):
        return f"--gps-loss-at: must be >= 0 s, got {at_s}"
    if for_s is not None and (at_s is None or not (math.isfinite(for_s) and for_s > 0)):
        return "--gps-loss-for: needs --gps-loss-at and a duration > 0 s"
    return None
