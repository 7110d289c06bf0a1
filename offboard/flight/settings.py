"""The flight loop's settings: rate, scenario, start, timeouts and what the companion may do."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopSettings:
    rate_hz: float = 30.0
    duration_s: float = 60.0  # scenario seconds to fly
    start_eta: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0)  # eta0 [x_m, y_m, z_m, psi_rad] (ENU)
    takeoff_alt_m: float = 2.5  # straight up to this height first, then across
    stale_after_s: float = 0.3
    heartbeat_timeout_s: float = 3.0
    # a gap in our loop this long: nothing is sent until a fresh heartbeat shows the mode. Half of the
    # shortest default offboard-loss timeout (PX4 COM_OF_LOSS_T 1 s; ArduPilot GUID_TIMEOUT 3 s): the
    # autopilot's timer runs from the last setpoint it received, older than our last period by the link
    gap_unsure_s: float = 0.5
    stream_before_engage_s: float = 1.2  # PX4 wants > 1 s of setpoints before OFFBOARD
    arm_confirm_s: float = 3.0  # heartbeat must show armed this long after the ACK
    start_tolerance_m: float = 0.25
    start_tolerance_rad: float = 0.15
    start_speed_m_s: float = 0.3
    start_dwell_s: float = 0.3
    start_timeout_s: float = 45.0  # climb + fly to start; then start anyway if within 1 m
    takeoff_timeout_s: float = 30.0
    land: bool = False
    land_timeout_s: float = 60.0  # with land: the heartbeat must show disarmed by then
    hold_settle_s: float = 0.5  # zero velocity streamed once the hold mode shows
    arm: bool = False  # the companion may arm the vehicle (--arm)
    takeover: bool = False  # ... and engage one already armed / in OFFBOARD/GUIDED
    ready_timeout_s: float = 90.0  # wait this long for the vehicle to become ready to arm
    stream_rate_hz: float = 50.0  # requested LOCAL_POSITION_NED / ATTITUDE rate
    quiet_streams: tuple[int, ...] = ()  # message ids the vehicle is asked to stop on our link
    vehicle_id: str = "1"
    trace_spool: str | None = None  # stream the flight's rows to this CSV (long flights)
    telemetry_latency_s: float = 0.0  # one way, vehicle -> us (half the measured round trip)
    max_position_error_m: float = 2.0  # the autopilot's horizontal accuracy past which we stop (link/health.py)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz
