"""Navigation health: whether the autopilot's position estimate may be flown on, from what it reports.

Pure (no I/O, no clock): `NavReports` keeps the newest of each report the session routes to it,
`navigation_verdict` turns them into a `NavVerdict`.

    PX4        ESTIMATOR_STATUS (230): ESTIMATOR_POS_HORIZ_REL/ABS, ESTIMATOR_GPS_GLITCH,
               pos_horiz_accuracy (1-sigma, metres)
    ArduPilot  EKF_STATUS_REPORT (193): EKF_POS_HORIZ_REL/ABS, EKF_CONST_POS_MODE, pos_horiz_variance
               (ArduPilot sends the innovation test ratio there: 1.0 means the EKF rejects GPS)
    both       GPS_RAW_INT (24): fix_type (h_acc, mm, where sent)

Position is trusted while the estimator says the horizontal position is valid, its accuracy is within
the limit, and the GPS that had a 3D fix still has one. A GPS fix lost is the first sign: PX4 keeps
its flags set while it dead-reckons (EKF2_NOAID_TOUT, 5 s by default) and only its accuracy grows, so
waiting for the flags would fly the drifting estimate until PX4's own failsafe acts. A report that
never arrived, or stopped arriving, makes the verdict unknown (a warning, not a stop): not every
autopilot or link sends them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.codec import EkfStatusReport, EstimatorStatus, GpsRawInt

# ESTIMATOR_STATUS_FLAGS / EKF_STATUS_FLAGS share their bit values
POS_HORIZ_REL = 8
POS_HORIZ_ABS = 16
CONST_POS_MODE = 128  # ArduPilot: EKF has neither absolute nor relative position (PX4 sets it otherwise)
GPS_GLITCH = 1024  # PX4: the EKF rejects the GPS
GPS_FIX_3D = 3
EKF_TEST_RATIO_LIMIT = 1.0  # ArduPilot's pos_horiz_variance (a test ratio) at which its EKF rejects GPS
REPORT_STALE_S = 2.0  # a report older than this no longer says anything

# the reports each autopilot sends and the rate asked for (Hz); none of them is required to fly
HEALTH_STREAMS: dict[Autopilot, tuple[int, ...]] = {
    Autopilot.PX4: (codec.MSG_ID_ESTIMATOR_STATUS, codec.MSG_ID_GPS_RAW_INT),
    Autopilot.ARDUPILOT: (codec.MSG_ID_EKF_STATUS_REPORT, codec.MSG_ID_GPS_RAW_INT),
}
HEALTH_RATE_HZ = 10.0


class NavReports:
    """The newest estimator and GPS reports of the vehicle, and whether its GPS ever had a 3D fix."""

    def __init__(self):
        self.estimator: EstimatorStatus | None = None
        self.ekf: EkfStatusReport | None = None
        self.gps: GpsRawInt | None = None
        self.gps_fix_seen = False  # a 3D fix was reported: losing it later is a GPS loss

    def on(self, value) -> None:
        if isinstance(value, EstimatorStatus):
            self.estimator = value
        elif isinstance(value, EkfStatusReport):
            self.ekf = value
        elif isinstance(value, GpsRawInt):
            self.gps = value
            if value.fix_type >= GPS_FIX_3D:
                self.gps_fix_seen = True


@dataclass(frozen=True)
class NavVerdict:
    """trusted: True, False (stop) or None (unknown: nothing to judge by); `why` says which report."""

    trusted: bool | None
    why: str
    flagged_t_s: float | None = None  # receive time of the report that withdrew the trust

    @property
    def unknown(self) -> bool:
        return self.trusted is None


def _fresh(report, now_s: float) -> bool:
    return report is not None and now_s - report.t_s <= REPORT_STALE_S


def _gps_note(gps: GpsRawInt | None) -> str:
    return "" if gps is None else f" (GPS fix {gps.fix_type}, {gps.satellites_visible} satellites)"


def navigation_verdict(autopilot: Autopilot | None, nav: NavReports, now_s: float, max_error_m: float) -> NavVerdict:
    """Whether the autopilot's horizontal position may be flown on now (see the module's rules)."""
    name = autopilot.value if autopilot is not None else "the vehicle"
    name = {"px4": "PX4", "ardupilot": "ArduPilot"}.get(name, name)
    gps = nav.gps
    if nav.gps_fix_seen and _fresh(gps, now_s) and gps.fix_type < GPS_FIX_3D:
        return NavVerdict(
            False,
            f"{name} reports GPS fix {gps.fix_type} ({gps.satellites_visible} satellites) after a 3D fix: "
            "its position is dead reckoning",
            gps.t_s,
        )
    estimator = nav.ekf if autopilot is Autopilot.ARDUPILOT else nav.estimator
    if nav.gps_fix_seen and gps is not None and not _fresh(gps, now_s) and _fresh(estimator, now_s):
        # the GPS alone went quiet (a link gone quiet as a whole is the link watch's business)
        return NavVerdict(
            False, f"{name}'s GPS_RAW_INT stopped {now_s - gps.t_s:.1f} s ago after a 3D fix: GPS lost", gps.t_s
        )
    if autopilot is Autopilot.ARDUPILOT:
        return _ekf_verdict(name, nav.ekf, gps, now_s, max_error_m)
    return _estimator_verdict(name, nav.estimator, gps, now_s, max_error_m)


def _estimator_verdict(name, est: EstimatorStatus | None, gps, now_s, max_error_m) -> NavVerdict:
    if est is None:
        return NavVerdict(None, f"{name} sent no ESTIMATOR_STATUS")
    if not _fresh(est, now_s):
        return NavVerdict(None, f"{name}'s ESTIMATOR_STATUS is {now_s - est.t_s:.1f} s old")
    if not est.flags & (POS_HORIZ_ABS | POS_HORIZ_REL):
        return NavVerdict(
            False,
            f"{name} reports no horizontal position (ESTIMATOR_STATUS flags {est.flags}){_gps_note(gps)}",
            est.t_s,
        )
    if est.flags & GPS_GLITCH:
        return NavVerdict(False, f"{name} reports a GPS glitch (ESTIMATOR_STATUS flags {est.flags})", est.t_s)
    acc = est.pos_horiz_accuracy_m
    if not math.isfinite(acc) or acc > max_error_m:
        return NavVerdict(
            False,
            f"{name}'s horizontal position accuracy is {acc:.2f} m, over --max-position-error {max_error_m:g} m"
            + _gps_note(gps),
            est.t_s,
        )
    return NavVerdict(True, f"{name}: horizontal position valid, accuracy {acc:.2f} m")


def _ekf_verdict(name, ekf: EkfStatusReport | None, gps, now_s, max_error_m) -> NavVerdict:
    if ekf is None:
        return NavVerdict(None, f"{name} sent no EKF_STATUS_REPORT")
    if not _fresh(ekf, now_s):
        return NavVerdict(None, f"{name}'s EKF_STATUS_REPORT is {now_s - ekf.t_s:.1f} s old")
    if ekf.flags & CONST_POS_MODE or not ekf.flags & (POS_HORIZ_ABS | POS_HORIZ_REL):
        return NavVerdict(
            False,
            f"{name} reports no horizontal position (EKF_STATUS_REPORT flags {ekf.flags}){_gps_note(gps)}",
            ekf.t_s,
        )
    ratio = ekf.pos_horiz_variance
    if not math.isfinite(ratio) or ratio >= EKF_TEST_RATIO_LIMIT:
        return NavVerdict(
            False, f"{name}'s EKF rejects its position measurements (horizontal test ratio {ratio:.2f})", ekf.t_s
        )
    if gps is not None and gps.h_acc_mm is not None and gps.h_acc_mm / 1e3 > max_error_m:
        return NavVerdict(
            False,
            f"{name}'s GPS accuracy is {gps.h_acc_mm / 1e3:.2f} m, over --max-position-error {max_error_m:g} m",
            gps.t_s,
        )
    return NavVerdict(True, f"{name}: horizontal position valid, test ratio {ratio:.2f}")
