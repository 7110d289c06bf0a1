"""link/health.py: the navigation verdict from what PX4 and ArduPilot report (ESTIMATOR_STATUS,
EKF_STATUS_REPORT, GPS_RAW_INT), decoded off the wire; a report that never came is unknown, not a stop."""

import pytest

from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.health import NavReports, navigation_verdict
from tests.fakes import mavlink, wire

PX4_OK = 1023  # what PX4 SIH reports in flight with a GPS fix
PX4_DEAD_RECKONING_LOST = 997  # POS_HORIZ_REL/ABS and VEL_HORIZ cleared


def _estimator(flags, acc_m, t=10.0):
    msg = mavlink.MAVLink_estimator_status_message(0, flags, 0, 0, 0, 0, 0, 0, acc_m, 0.1)
    return codec.decode(wire(msg, 1, 1), t)


def _ekf(flags, ratio, t=10.0):
    msg = mavlink.MAVLink_ekf_status_report_message(flags, 0.1, ratio, 0.1, 0.1, 0.0)
    return codec.decode(wire(msg, 1, 1), t)


def _gps(fix, t=10.0, sats=10, h_acc_mm=0):
    msg = mavlink.MAVLink_gps_raw_int_message(0, fix, 0, 0, 0, 70, 100, 0, 0, sats, 0, h_acc_mm, 0, 0, 0, 0)
    return codec.decode(wire(msg, 1, 1), t)


def _reports(*values):
    nav = NavReports()
    for v in values:
        nav.on(v)
    return nav


def test_px4_valid_position_is_trusted():
    v = navigation_verdict(Autopilot.PX4, _reports(_gps(3), _estimator(PX4_OK, 0.3)), 10.1, 2.0)
    assert v.trusted is True


def test_px4_flags_cleared_stop():
    v = navigation_verdict(Autopilot.PX4, _reports(_estimator(PX4_DEAD_RECKONING_LOST, 0.3)), 10.1, 2.0)
    assert v.trusted is False and "no horizontal position" in v.why and v.flagged_t_s == 10.0


def test_px4_accuracy_over_the_limit_stops():
    v = navigation_verdict(Autopilot.PX4, _reports(_gps(3), _estimator(PX4_OK, 2.5)), 10.1, 2.0)
    assert v.trusted is False and "2.50 m, over --max-position-error 2 m" in v.why
    assert navigation_verdict(Autopilot.PX4, _reports(_estimator(PX4_OK, 2.5)), 10.1, 3.0).trusted is True


def test_gps_fix_lost_after_a_fix_stops_at_once_while_the_flags_still_say_valid():
    nav = _reports(_gps(3, t=9.0), _estimator(PX4_OK, 0.3), _gps(0, t=10.0, sats=0))
    v = navigation_verdict(Autopilot.PX4, nav, 10.05, 2.0)
    assert v.trusted is False and "GPS fix 0" in v.why and v.flagged_t_s == 10.0


def test_no_gps_fix_ever_is_not_a_loss():  # a vehicle flying on vision has none from the start
    v = navigation_verdict(Autopilot.PX4, _reports(_gps(0), _estimator(PX4_OK, 0.3)), 10.1, 2.0)
    assert v.trusted is True


@pytest.mark.parametrize("autopilot", [Autopilot.PX4, Autopilot.ARDUPILOT])
def test_missing_stream_is_unknown_not_a_stop(autopilot):
    v = navigation_verdict(autopilot, NavReports(), 10.0, 2.0)
    assert v.trusted is None and v.unknown and "sent no" in v.why
    stale = navigation_verdict(autopilot, _reports(_estimator(PX4_OK, 0.3), _ekf(0x3FF & ~128, 0.1)), 20.0, 2.0)
    assert stale.trusted is None and "s old" in stale.why


def test_ardupilot_ekf_flags_and_test_ratio():
    good = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512  # EKF_STATUS_FLAGS as Copter reports a healthy EKF
    assert navigation_verdict(Autopilot.ARDUPILOT, _reports(_gps(3), _ekf(good, 0.1)), 10.1, 2.0).trusted
    const = navigation_verdict(Autopilot.ARDUPILOT, _reports(_ekf(good | 128, 0.1)), 10.1, 2.0)
    assert const.trusted is False and "EKF_STATUS_REPORT flags" in const.why
    rejected = navigation_verdict(Autopilot.ARDUPILOT, _reports(_ekf(good, 1.2)), 10.1, 2.0)
    assert rejected.trusted is False and "test ratio 1.20" in rejected.why
    coarse = navigation_verdict(Autopilot.ARDUPILOT, _reports(_gps(3, h_acc_mm=3500), _ekf(good, 0.1)), 10.1, 2.0)
    assert coarse.trusted is False and "3.50 m" in coarse.why


def test_gps_raw_int_falling_silent_after_a_fix_is_a_loss():
    nav = _reports(_gps(3, t=10.0), _estimator(PX4_OK, 0.3, t=13.0))
    v = navigation_verdict(Autopilot.PX4, nav, 13.0, 2.0)
    assert v.trusted is False and "stopped" in v.why
    # everything silent (the link, not the GPS): unknown here; the link watch acts on it
    everything = navigation_verdict(
        Autopilot.PX4, _reports(_gps(3, t=10.0), _estimator(PX4_OK, 0.3, t=10.0)), 13.0, 2.0
    )
    assert everything.trusted is None
