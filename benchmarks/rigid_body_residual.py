"""Why a controller is (not) best on the 6-DoF plant: the model's residual and the estimators' settings.

Two measurements, both lockstep (controller and plant in one process, deterministic), printed:

    python benchmarks/rigid_body_residual.py mismatch --config config/vehicles/rigid-body-prior.toml
    python benchmarks/rigid_body_residual.py ablation --config config/vehicles/rigid-body.toml --condition wind

mismatch: the plant flown open-loop in hover with a sine velocity command on one axis; per frequency,
the eq. (40) residual r = M nu' + C(nu) nu - mu_acted that the momentum observer is fed (mu_acted: the
command after the vehicle file's believed dead time and lag), as a complex ratio G_r = r / mu, and
|L| = |G_r K_o / (j w + K_o)|: how much of that residual the observer passes into d_hat at the
vehicle file's (capped) bandwidth K_o. A model that matched the plant would give r = 0.

ablation: the paper reference, 40 s (as benchmarks/rigid_body_table.py), for mod and adaptive_mod with
the adaptive law's sigma feedback or bias adaptation off and the observer's delay margin lowered;
per cell the rmse after 10 s, the per-axis rms error and the mean z error.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigid_body_table import CONDITIONS, VEHICLE, lockstep_flight

FREQUENCIES_HZ = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
AMPLITUDE_M_S = 0.5
# (controller, [controller] overrides, [controller.adaptive] overrides)
CELLS = (
    ("mod", {}, {}),
    ("adaptive_mod", {}, {}),
    ("adaptive_mod", {}, {"K_sigma": (0.0,) * 4}),
    ("adaptive_mod", {}, {"gamma_bias": (0.0,) * 4}),
    ("mod", {"observer_delay_margin": 0.2}, {}),
    ("adaptive_mod", {"observer_delay_margin": 0.2}, {}),
    ("mod", {"observer_delay_margin": 0.1}, {}),
    ("adaptive_mod", {"observer_delay_margin": 0.1}, {}),
)


def mismatch(config, axis: int, f_hz: float) -> complex:
    """G_r at f_hz on one axis: the residual's Fourier coefficient over the command's (steady part)."""
    from flightspec.autopilot import ResponseSpec, VelocityLoop
    from offboard.controllers.delay import belief_of
    from offboard.estimators import MomentumObserver
    from sitl_plant.rigid_body import RigidBodyPlant

    belief = belief_of(config.vehicle, config.controller)
    dt = config.controller.dt
    plant = RigidBodyPlant((0.0, 0.0, 5.0, 0.0), h=1.0 / 200.0)
    plant.start_hovering()
    loop = VelocityLoop(ResponseSpec(belief.dead_time_s, belief.lag_s))
    raw = MomentumObserver(config.vehicle.xi, config.vehicle.offset_m[:2], np.full(4, 1e9), dt)  # d_hat = r
    n = int(max(20.0, 6.0 / f_hz) / dt)
    residual, command = np.zeros(n), np.zeros(n)
    for k in range(n):
        t = k * dt
        mu = np.zeros(4)
        mu[axis] = AMPLITUDE_M_S * np.sin(2 * np.pi * f_hz * t)
        acted = np.mean([loop.effective(t - dt + (j + 0.5) * dt / 4, dt / 4) for j in range(4)], axis=0)
        residual[k] = raw.step(np.array(plant.nu), acted if k else np.zeros(4))[axis]
        command[k] = mu[axis]
        loop.push(t, mu)
        for _ in range(round(dt / plant.h)):
            plant.step(tuple(mu), None)
    keep = np.arange(n) >= n // 3
    phasor = np.exp(-2j * np.pi * f_hz * np.arange(n)[keep] * dt)
    return complex((residual[keep] @ phasor) / (command[keep] @ phasor))


def run_mismatch(config, axis: int) -> None:
    from offboard.controllers.delay import belief_of, observer_gain

    c = config.controller
    K_o = observer_gain(c.K_o, belief_of(config.vehicle, c), c.observer_delay_margin)[axis]
    print(f"axis {'xyzψ'[axis]}, observer bandwidth K_o {K_o:.2f} rad/s")
    print("| f (Hz) | abs(G_r) | arg G_r (deg) | abs(L) |")
    print("|---|---|---|---|")
    for f in FREQUENCIES_HZ:
        g = mismatch(config, axis, f)
        w = 2 * np.pi * f
        print(
            f"| {f:.2f} | {abs(g):.2f} | {np.degrees(np.angle(g)):.0f} | {abs(g * K_o / (1j * w + K_o)):.2f} |",
            flush=True,
        )


def run_ablation(config, condition: str, duration_s: float) -> None:
    from offboard.experiment.metrics import summarize, tracking_error

    print("| controller | change | rmse after 10 s (m) | rms x / y / z (m) | mean z error (m) | limit cycle |")
    print("|---|---|---|---|---|---|")
    for controller, ctrl_over, adaptive_over in CELLS:
        c = config.controller
        c = replace(c, **ctrl_over, adaptive=replace(c.adaptive, **adaptive_over))
        trace = lockstep_flight(controller, condition, duration_s, replace(config, controller=c))
        if isinstance(trace, str):
            print(f"| {controller} | {ctrl_over or ''}{adaptive_over or ''} | {trace} | | | |")
            continue
        r = summarize(trace, c.mu_max)
        e = tracking_error(trace)[trace.array("t") >= 10.0]
        rms = np.sqrt(np.mean(e[:, :3] ** 2, axis=0))
        change = ", ".join(
            f"{k} {v[0] if isinstance(v, tuple) else v}" for k, v in {**ctrl_over, **adaptive_over}.items()
        )
        cycles = [f"{'xyzψ'[i]} {f:.2f} Hz" for i, f in enumerate(r["chatter"]["limit_cycle_hz"]) if f is not None]
        print(
            f"| {controller} | {change or 'as in the file'} | {r['pos_rmse_after_10s_m']:.3f} | "
            f"{' / '.join(f'{v:.3f}' for v in rms)} | {e[:, 2].mean():.3f} | {', '.join(cycles) or 'none'} |",
            flush=True,
        )


def main(argv: list[str] | None = None) -> int:
    from offboard.config import load_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("mismatch", "ablation"))
    ap.add_argument("--config", type=Path, default=VEHICLE, help="vehicle file (%(default)s)")
    ap.add_argument("--axis", type=int, default=0, choices=range(4), help="mismatch: 0 x, 1 y, 2 z, 3 yaw")
    ap.add_argument("--condition", choices=tuple(CONDITIONS), default="wind", help="ablation: air (%(default)s)")
    ap.add_argument("--duration", type=float, default=40.0, help="ablation: scenario seconds (%(default)s)")
    args = ap.parse_args(argv)
    config = load_config(args.config)
    print(f"{args.config.name}; load {Path('/proc/loadavg').read_text().split()[0]}")
    if args.what == "mismatch":
        run_mismatch(config, args.axis)
    else:
        run_ablation(config, args.condition, args.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
