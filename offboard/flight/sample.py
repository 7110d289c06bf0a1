"""One loop period as a telemetry StepSample (pure: the loop hands in what it knows)."""

from __future__ import annotations

import math

from offboard.telemetry.sink import StepSample

Z4 = (0.0,) * 4


def step_sample(
    *,
    vehicle_id: str,
    seq: int,
    t_s: float,
    state,
    step,
    mu_sent,
    start_eta,
    loop_ms: float,
    age_s: float,
    controller: str,
    status: str,
    mode: str,
    armed: bool,
) -> StepSample:
    """`state`: VehicleState or None; `step`: the ControlStep of this period while tracking, else None."""
    eta = tuple(state.eta) if state is not None else (math.nan,) * 4
    nu = tuple(state.nu) if state is not None else (math.nan,) * 4
    tracking = step is not None
    return StepSample(
        vehicle_id=vehicle_id,
        seq=seq,
        t_s=t_s,
        eta=eta,
        nu=nu,
        eta_ref=tuple(step.eta_ref) if tracking else tuple(start_eta),
        mu=tuple(float(v) for v in mu_sent),
        d_hat_observer=tuple(step.d_hat_observer) if tracking else Z4,
        d_hat_adaptive=tuple(step.d_hat_adaptive) if tracking else Z4,
        xi_hat=tuple(step.xi_hat) if tracking else (),
        solve_ms=float(step.solve_ms) if tracking else 0.0,
        compute_ms=float(step.compute_ms) if tracking else 0.0,
        loop_ms=loop_ms,
        telemetry_age_ms=age_s * 1e3 if math.isfinite(age_s) else -1.0,
        controller=controller,
        status=status,
        extra={"mode": mode, "armed": armed},
        mu_nmpc=tuple(step.mu_nmpc) if tracking else (),
        mu_adaptive=tuple(step.mu_adaptive) if tracking else (),
        iterations=int(step.iterations) if tracking else -1,
        ok=bool(step.ok) if tracking else True,
        fallback=step.fallback.value if tracking else "none",
        link=f"{mode}{' armed' if armed else ''}",
    )
