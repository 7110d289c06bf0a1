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
    estimate/adaptive, timing, status — see docs/telemetry.md. The fields after `extra`
    are optional (defaults mean "not known"), so a loop that fills only the first ones
    still produces valid telemetry."""

    vehicle_id: str
    seq: int
    t_s: float  # scenario time
    eta: tuple[float, ...]  # [x_m, y_m, z_m, psi_rad]
    nu: tuple[float, ...]  # [u_l_m_s, u_m_m_s, u_n_m_s, omega_rad_s]
    eta_ref: tuple[float, ...]
    mu: tuple[float, ...]  # command sent [m/s, m/s, m/s, rad/s] body FLU
    d_hat_observer: tuple[float, ...]
    d_hat_adaptive: tuple[float, ...]
    xi_hat: tuple[float, ...]
    solve_ms: float
    compute_ms: float
    loop_ms: float
    telemetry_age_ms: float
    controller: str
    status: str  # solver status / fallback / link state
    extra: dict = field(default_factory=dict)
    mu_nmpc: tuple[float, ...] = ()  # NMPC part mu_c (empty: unknown)
    mu_adaptive: tuple[float, ...] = ()  # adaptive part mu_hat_u (empty: unknown / unused)
    iterations: int = -1  # solver iterations (-1: unknown)
    ok: bool = True  # solver succeeded this period
    fallback: str = "none"  # offboard.controllers.nmpc.Fallback value
    link: str = ""  # link / vehicle state as the loop sees it, e.g. "offboard"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_control_step(
        cls,
        vehicle_id: str,
        seq: int,
        t_s: float,
        eta,
        nu,
        step,
        *,
        loop_ms: float,
        telemetry_age_ms: float,
        controller: str,
        link: str = "",
        extra: dict | None = None,
    ) -> StepSample:
        """Build a sample from a ControlStep (duck-typed, so this module imports no controller)."""

        def vec(v) -> tuple[float, ...]:
            return tuple(float(x) for x in v)

        fallback = getattr(step.fallback, "value", str(step.fallback))
        return cls(
            vehicle_id=vehicle_id,
            seq=int(seq),
            t_s=float(t_s),
            eta=vec(eta),
            nu=vec(nu),
            eta_ref=vec(step.eta_ref),
            mu=vec(step.mu),
            d_hat_observer=vec(step.d_hat_observer),
            d_hat_adaptive=vec(step.d_hat_adaptive),
            xi_hat=vec(step.xi_hat),
            solve_ms=float(step.solve_ms),
            compute_ms=float(step.compute_ms),
            loop_ms=float(loop_ms),
            telemetry_age_ms=float(telemetry_age_ms),
            controller=controller,
            status=str(step.status),
            extra=dict(extra or {}),
            mu_nmpc=vec(step.mu_nmpc),
            mu_adaptive=vec(step.mu_adaptive),
            iterations=int(step.iterations),
            ok=bool(step.ok),
            fallback=fallback,
            link=link,
        )


class TelemetrySink(Protocol):
    def publish(self, sample: StepSample) -> None: ...

    def close(self) -> None: ...


class NullSink:
    """Telemetry switched off."""

    def publish(self, sample: StepSample) -> None:
        pass

    def close(self) -> None:
        pass
