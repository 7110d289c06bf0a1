"""sitl_plant/navigation.py: the --gps-loss-at fault as each persona reports it (GPS_RAW_INT fix 0 at
once, flags kept while dead reckoning, then cleared; the reported position drifts; the fix back)."""

from sitl_plant.navigation import (
    AP_DEAD_RECKONING_S,
    AP_FLAGS_NO_POSITION,
    AP_FLAGS_OK,
    DEAD_RECKONING_S,
    PX4_FLAGS_NO_POSITION,
    PX4_FLAGS_OK,
    Navigation,
    valid_loss,
)


def _nav(px4=True, at=2.0, for_s=None):
    nav = Navigation(px4, at, for_s)
    nav.airborne_t0 = 10.0  # lift-off at t = 10 s: the loss at 12 s
    return nav


def test_healthy_before_the_loss():
    nav = _nav()
    assert nav.gps_raw_int(11.9, 0, 0, 0).fix_type == 3
    est = nav.estimator_status(11.9)
    assert est.flags == PX4_FLAGS_OK and est.pos_horiz_accuracy < 0.5
    assert nav.drift_ne(11.9) == (0.0, 0.0)


def test_px4_loss_fix_zero_at_once_flags_cleared_after_dead_reckoning():
    nav = _nav()
    assert nav.gps_raw_int(12.0, 0, 0, 0).fix_type == 0
    assert nav.estimator_status(12.0 + DEAD_RECKONING_S - 0.1).flags == PX4_FLAGS_OK  # as PX4: flags kept
    late = nav.estimator_status(12.0 + DEAD_RECKONING_S)
    assert late.flags == PX4_FLAGS_NO_POSITION and late.pos_horiz_accuracy > 1.5
    n, e = nav.drift_ne(16.0)
    assert n > 1.0 and e > 0.5
    assert "lost at t=12.000 s" in nav.console(12.01) and nav.console(12.02) is None


def test_ardupilot_loss_and_the_fix_back():
    nav = _nav(px4=False, for_s=8.0)
    assert nav.ekf_status_report(12.0 + AP_DEAD_RECKONING_S - 0.5).flags == AP_FLAGS_OK
    assert nav.ekf_status_report(11.0).flags == AP_FLAGS_OK
    assert nav.ekf_status_report(12.0 + AP_DEAD_RECKONING_S + 0.5).flags == AP_FLAGS_NO_POSITION
    assert nav.gps_raw_int(20.5, 0, 0, 0).fix_type == 3 and nav.drift_ne(20.5) == (0.0, 0.0)


def test_no_loss_before_lift_off_and_bad_options():
    nav = Navigation(True, 0.0)
    assert nav.lost_for(5.0) is None  # on the ground: the clock has not started
    assert valid_loss(-1.0, None) and valid_loss(None, 3.0) and valid_loss(2.0, 0.0)
    assert valid_loss(2.0, 3.0) is None
