"""flight/navigation.py: the per-period navigation check: a missing report is warned about once
(after the grace) and never stops; a lost fix gives the stop message with the delay since the report."""

from types import SimpleNamespace

from offboard.flight.navigation import NavigationWatch
from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.health import NavReports


def _watch():
    lines = []
    nav = NavReports()
    session = SimpleNamespace(
        autopilot=Autopilot.PX4, vehicle=SimpleNamespace(nav=nav), arrival_rate_hz=lambda msg_id, now, w: 10.0
    )
    return NavigationWatch(session, 2.0, lines.append, grace_s=3.0), nav, lines


def test_missing_reports_warn_once_and_never_stop():
    watch, _, lines = _watch()
    assert all(watch.check(t / 10) is None for t in range(0, 100))
    assert len(lines) == 1 and "navigation health unknown: PX4 sent no ESTIMATOR_STATUS" in lines[0]


def test_fix_lost_gives_the_stop_message_and_the_summary():
    watch, nav, lines = _watch()
    nav.on(codec.GpsRawInt(1.0, 1, 3, 10, 70, None))
    nav.on(codec.EstimatorStatus(1.0, 1, 895, 0.4, 0.1))
    assert watch.check(1.05) is None
    nav.on(codec.GpsRawInt(2.0, 1, 0, 0, 65535, None))
    why = watch.check(2.03)
    assert why.startswith("navigation: PX4 reports GPS fix 0") and "(0.030 s after the report); stopping" in why
    s = watch.summary()
    assert s["lost"]["seen_s_after_report"] == 0.03 and s["reports_hz"] == {
        "ESTIMATOR_STATUS": 10.0,
        "GPS_RAW_INT": 10.0,
    }
    assert not lines
