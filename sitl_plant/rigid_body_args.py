"""`sitl-plant --physics rigid-body` and its wind options: parsing, strict validation, building.

Kept apart from sitl_plant.rigid_body so that the CLI parses (and `--help` works) without
the optional RotorPy install; the model is imported only when it is asked for.
"""

from __future__ import annotations

import argparse

from sitl_plant.physics import Params, Vec4
from sitl_plant.rigid_body_wind import WindSpec, parse_vector

PHYSICS_CHOICES = ("model-form", "rigid-body")


def add_args(ap: argparse.ArgumentParser) -> None:
    g = ap.add_argument_group("physics")
    g.add_argument(
        "--physics",
        choices=PHYSICS_CHOICES,
        default="model-form",
        help="model-form: the paper's eq. (40) (default); rigid-body: a 6-DoF quadrotor (RotorPy airframe, "
        "rotor dynamics, drag, wind) under a PX4-like velocity/attitude/rate cascade "
        "(needs the 'sixdof' extra)",
    )
    g.add_argument(
        "--wind-mean",
        default=None,
        metavar="E,N,U",
        help="rigid-body: mean wind, the air's velocity in ENU (m/s), e.g. 3,0,0 blows toward east (default: none)",
    )
    g.add_argument(
        "--wind-turbulence",
        default=None,
        metavar="SIGMA[,SV,SW]",
        help="rigid-body: Dryden turbulence intensity (m/s): one value for all axes, or "
        "along-wind, across-wind, vertical (default: none)",
    )
    g.add_argument(
        "--wind-altitude",
        type=float,
        default=5.0,
        metavar="M",
        help="rigid-body: altitude for the Dryden length scales (default %(default)s m)",
    )
    g.add_argument("--wind-seed", type=int, default=0, help="rigid-body: seed of the turbulence")


def default_physics_hz(args: argparse.Namespace) -> float:
    """300 Hz for eq. (40); 200 Hz for the rigid body (its step costs ~20x more; rotors tau 0.05 s)."""
    return 200.0 if args.physics == "rigid-body" else 300.0


def wind_from_args(args: argparse.Namespace) -> WindSpec:
    """The wind the options ask for; ValueError naming the option when it is malformed or misplaced."""
    given = [
        name
        for name, value in (("--wind-mean", args.wind_mean), ("--wind-turbulence", args.wind_turbulence))
        if value is not None
    ]
    if given and args.physics != "rigid-body":
        raise ValueError(
            f"{given[0]} needs --physics rigid-body (eq. (40) has no wind; its disturbance "
            "is the scenario's [disturbance])"
        )
    try:
        mean = parse_vector(args.wind_mean, "--wind-mean") if args.wind_mean is not None else (0.0, 0.0, 0.0)
        sigma = (
            parse_vector(args.wind_turbulence, "--wind-turbulence", allow_scalar=True)
            if args.wind_turbulence is not None
            else (0.0, 0.0, 0.0)
        )
        return WindSpec(mean, sigma, args.wind_altitude, args.wind_seed)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("--") else f"--wind options: {msg}") from None


def build(args: argparse.Namespace, eta0: Vec4):
    """The rigid-body PhysicsModel (raises sitl_plant.rigid_body.MissingExtra without RotorPy)."""
    from sitl_plant.rigid_body import RigidBodyPlant

    return RigidBodyPlant(eta0, h=1.0 / args.physics_hz, wind=wind_from_args(args))


def mode_params(args: argparse.Namespace, params: Params) -> Params:
    """The eq. (40) parameters the autopilot's own modes use (gain, braking distance)."""
    if args.physics != "rigid-body":
        return params
    from sitl_plant.rigid_body import equivalent_params

    return equivalent_params()
