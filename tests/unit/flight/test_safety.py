"""The safety monitor's verdicts, pure math: engage/start refusals, the floor, the fence, staleness."""

import math

import numpy as np
import pytest

from flightspec.vehicle import Geofence
from offboard.flight.safety import SafetyLimits, SafetyMonitor

BOX = Geofence("box", 10.0, x_m=(-5.0, 5.0), y_m=(-5.0, 5.0))


@pytest.mark.parametrize(
    "armed, mode, arm, takeover, refused",
    [
        (False, "POSCTL", False, False, "--arm was not given"),
        (False, "POSCTL", True, False, None),
        (True, "POSCTL", True, False, "already armed in POSCTL"),
        (False, "OFFBOARD", True, False, "already disarmed in OFFBOARD"),
        (True, "POSCTL", False, True, None),  # takeover of an armed vehicle needs no --arm
        (False, "OFFBOARD", False, True, "--arm was not given"),
    ],
)
def test_engage_refusal(armed, mode, arm, takeover, refused):
    verdict = SafetyMonitor.engage_refusal(armed, mode, "OFFBOARD", arm, takeover)
    assert (verdict is None) if refused is None else (refused in verdict)


def test_start_refusal_distance_floor_fence():
    mon = SafetyMonitor(SafetyLimits(max_start_distance_m=10.0, min_altitude_m=0.5, geofence=BOX))
    assert mon.start_refusal((0, 0, 0, 0), (3, 4, 1, 0)) is None
    assert "from the vehicle" in mon.start_refusal((0, 0, 0, 0), (8, 8, 1, 0))
    assert "below the minimum altitude" in mon.start_refusal((0, 0, 0, 0), (0, 0, 0.3, 0))
    assert "start [4.0, 5.5, 1.0] m is outside the geofence" in mon.start_refusal((0, 0, 0, 0), (4, 5.5, 1, 0))
    assert "vehicle is outside" in mon.start_refusal((6, 0, 0, 0), (4, 0, 1, 0))
    assert "not finite" in mon.start_refusal((math.nan, 0, 0, 0), (0, 0, 1, 0))


def test_floor_limits_the_modelled_descent_only():
    mon = SafetyMonitor(SafetyLimits(min_altitude_m=1.0, floor_lookahead_s=1.5))
    eta = np.array([0.0, 0.0, 2.5, 0.0])
    # at 1.5 m above the floor: at most 1 m/s down
    np.testing.assert_allclose(mon.clamp_floor([1, 2, -3, 0.5], eta), [1, 2, -1, 0.5])
    assert mon.clamp_floor([0, 0, -0.5, 0], eta)[2] == -0.5
    # cancelling an upward push of 2 (d_hat_z) with mu_z = -2.5 is a 0.5 m/s descent: allowed
    assert mon.clamp_floor([0, 0, -2.5, 0], eta, d_hat_z=2.0)[2] == -2.5
    assert mon.clamp_floor([0, 0, -3.5, 0], eta, d_hat_z=2.0)[2] == pytest.approx(-3.0)
    # ... unless the vehicle is measured falling faster than allowed: then the push is not believed
    assert mon.clamp_floor([0, 0, -2.5, 0], eta, d_hat_z=2.0, vz_measured_m_s=-0.5)[2] == -2.5
    assert mon.clamp_floor([0, 0, -2.5, 0], eta, d_hat_z=2.0, vz_measured_m_s=-1.6)[2] == pytest.approx(-1.0)
    assert mon.clamp_floor([0, 0, -2.5, 0], eta, d_hat_z=-0.5, vz_measured_m_s=-1.6)[2] == pytest.approx(-0.5)
    # falling at twice the rate allowed (it would cross the floor in half the look-ahead): pull up
    assert mon.clamp_floor([0, 0, -2.5, 0], eta, d_hat_z=2.0, vz_measured_m_s=-2.2)[2] == pytest.approx(2.2)
    assert mon.clamp_floor([0, 0, 3.0, 0], eta, vz_measured_m_s=-2.2)[2] == 3.0
    # damping xi16: the steady descent is (mu + d) / xi16
    assert mon.clamp_floor([0, 0, -3, 0], eta, damping_z=0.5)[2] == pytest.approx(-0.5)
    # below the floor: no descent at all, climbs pass
    low = np.array([0.0, 0.0, 0.7, 0.0])
    assert mon.clamp_floor([0, 0, -0.1, 0], low)[2] == 0.0 and mon.clamp_floor([0, 0, 0.4, 0], low)[2] == 0.4


def test_fence_breach_on_command_and_on_measured_velocity():
    mon = SafetyMonitor(SafetyLimits(geofence=BOX, fence_lookahead_s=1.0))
    eta = np.array([4.0, 0.0, 3.0, math.pi / 2])  # facing +y (ENU yaw 90 deg)
    assert mon.fence_breach([0.5, 0, 0, 0], eta) is None  # body forward = +y: 1 m -> y = 0.5
    assert "command" in mon.fence_breach([0, -1.5, 0, 0], eta)  # body right (-y FLU) = +x: x = 5.5
    assert mon.fence_breach([0, 0, 0, 0], eta, nu=[0, 0, 0, 0]) is None
    assert "velocity" in mon.fence_breach([0, 0, 0, 0], eta, nu=[0, -1.2, 0, 0])
    assert "ceiling" not in (mon.fence_breach([0, 0, 6.5, 0], eta) or "") and mon.fence_breach([0, 0, 7.5, 0], eta)
    assert "outside the geofence at" in mon.fence_breach([0, 0, 0, 0], [6.0, 0, 3, 0])
    assert SafetyMonitor(SafetyLimits()).fence_breach([4, 4, 4, 0], eta) is None  # no fence


def test_stale_verdict_needs_a_heartbeat_after_the_gap():
    mon = SafetyMonitor(SafetyLimits(stale_limit_s=2.0))
    assert mon.stale_verdict(None, 10.0, 9.9) is None
    assert mon.stale_verdict(5.0, 6.9, 6.5) is None  # within the limit
    assert "heartbeats still arrive" in mon.stale_verdict(5.0, 7.1, 6.5)
    assert mon.stale_verdict(5.0, 7.1, 4.9) is None  # no heartbeat since: link loss, not this
