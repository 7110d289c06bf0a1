"""What the control loop hands to telemetry each period, and the sink interface.

The loop never waits on a sink: `publish()` must return at once (a real sink drops
and counts when it cannot keep up). Transports (Zenoh, files) implement TelemetrySink.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Protocol


@dataclass(frozen=True)
class StepSample:
    """One control period, in the model frames (ENU inertial, FLU body), SI units.

    Topics under <prefix>/<vehicle_id>/: state, reference, command, estimate/observer,
    estimate/adaptive, timing, status — see docs/telemetry.md."""

    vehicle_id: str
    seq: int
    t_s: float                        # scenario time
    eta: tuple[float, ...]            # [x_m, y_m, z_m, psi_rad]
    nu: tuple[float, ...]             # [u_l_m_s, u_m_m_s, u_n_m_s, omega_rad_s]
    eta_ref: tuple[float, ...]
    mu: tuple[float, ...]             # command sent [m/s, m/s, m/s, rad/s] body FLU
    d_hat_observer: tuple[float, ...]
    d_hat_adaptive: tuple[float, ...]
    xi_hat: tuple[float, ...]
    solve_ms: float
    compute_ms: float
    loop_ms: float
    telemetry_age_ms: float
    controller: str
    status: str                       # solver status / fallback / link state
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


class TelemetrySink(Protocol):
    def publish(self, sample: StepSample) -> None: ...

    def close(self) -> None: ...


class NullSink:
    """Telemetry switched off."""

    def publish(self, sample: StepSample) -> None:
        pass

    def close(self) -> None:
        pass
