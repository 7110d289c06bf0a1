"""`sitl-plant`: run the simulated vehicle (also `python -m sitl_plant.cli`)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np

from flightspec import SpecError, load_scenario, load_vehicle
from flightspec.autopilot import VelocityLoop
from flightspec.cli_help import HelpFormatter, add_version
from flightspec.signing import allow_unsigned, load_signing_key
from sitl_plant import rigid_body_args
from sitl_plant import ros2 as truth_ros2
from sitl_plant import telemetry as truth_telemetry
from sitl_plant.endpoint import TcpServerLink, UdpLink
from sitl_plant.loop import LoopConfig, SimLoop, WallClock
from sitl_plant.modes import Options, Persona, Vehicle
from sitl_plant.navigation import valid_loss
from sitl_plant.physics import Params, PhysicsModel, Plant

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO / "config" / "m100.toml"
DEFAULT_SCENARIO = REPO / "config" / "scenarios" / "paper.toml"


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not (0 < int(port) < 65536):
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError("must be > 0")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sitl-plant",
        formatter_class=HelpFormatter,
        description=(
            "PX4-like (or ArduPilot-like) simulated quadrotor over MAVLink 2 / UDP: the paper's "
            "eq. (40) model with the scenario's disturbance."
        ),
    )
    add_version(ap)
    ap.add_argument(
        "--config", type=Path, default=DEFAULT_CONFIG, help="vehicle file ([vehicle], [home], [sensor_noise])"
    )
    ap.add_argument(
        "--scenario",
        type=Path,
        default=DEFAULT_SCENARIO,
        help="scenario file: disturbance, spawn x/y/yaw (on the ground), [plant] xi override",
    )
    ap.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="which autopilot's modes, commands and streams to imitate",
    )
    ap.add_argument("--instance", type=int, default=0, help="PX4 instance I: ports 14580+I -> 14540+I, 18570+I")
    ap.add_argument("--speedup", type=_positive, default=1.0, help="simulation time runs S x wall time")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    ap.add_argument("--bind", default="0.0.0.0", help="address the UDP/TCP sockets bind to")
    ap.add_argument("--gcs-target", type=_hostport, default=("127.0.0.1", 14550), help="GCS link target HOST:PORT")
    ap.add_argument(
        "--no-gcs",
        action="store_true",
        help="no GCS link (port 18570+I): nothing streamed to a ground station, e.g. a fleet's plants",
    )
    ap.add_argument(
        "--offboard-target",
        type=_hostport,
        default=None,
        help="offboard link target before a peer speaks (default 127.0.0.1:14540+I)",
    )
    ap.add_argument(
        "--tcp-port", type=int, default=None, help="ArduPilot persona: TCP server port (default 5760+10*I; 0 disables)"
    )
    ap.add_argument("--offboard-timeout", type=_positive, default=1.0, help="offboard loss after S s (COM_OF_LOSS_T)")
    ap.add_argument(
        "--failsafe",
        choices=("rtl", "hold", "land"),
        default="rtl",
        help="PX4 action on offboard loss (default rtl: real PX4 without RC)",
    )
    ap.add_argument(
        "--sysid",
        type=int,
        default=None,
        help="MAVLink system id (default: PX4 instance + 1 as PX4 SITL, modulo 255; ArduPilot 1)",
    )
    ap.add_argument("--guided-timeout", type=_positive, default=3.0, help="ArduPilot GUID_TIMEOUT (s)")
    ap.add_argument(
        "--disturbance-clock",
        choices=("scenario", "airborne", "boot"),
        default="scenario",
        help="d(t) on the companion's scenario clock (default: t = 0 when tracking starts, told by "
        "NAMED_VALUE_FLOAT scn_t), since first airborne after arming, or since boot",
    )
    ap.add_argument("--no-disturbance", action="store_true", help="ignore the scenario's disturbance")
    ap.add_argument(
        "--physics-hz",
        type=float,
        default=None,
        help="fixed integration rate (>= 200; default 300, 200 with --physics rigid-body)",
    )
    ap.add_argument(
        "--truth-log", type=Path, default=None, help="CSV of the true state, mu and d (flushed per row; default: none)"
    )
    ap.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing (default: off): 64 hex chars or 32 raw bytes; unsigned commands and setpoints "
        "are then refused (HEARTBEAT and RADIO_STATUS excepted) and counted",
    )
    ap.add_argument(
        "--duration",
        type=_positive,
        default=None,
        help="stop after this much simulation time (s; default: run until stopped)",
    )
    ap.add_argument(
        "--gps-loss-at",
        type=float,
        default=None,
        metavar="S",
        help="fault: the GPS loses its fix S s of simulation time after lift-off: GPS_RAW_INT fix 0, the "
        "estimator dead-reckons (position drifts, accuracy grows, flags cleared after 5 s) (default: never)",
    )
    ap.add_argument(
        "--gps-loss-for",
        type=float,
        default=None,
        metavar="S",
        help="with --gps-loss-at: the fix comes back after S s (default: lost for good)",
    )
    rigid_body_args.add_args(ap)
    truth_telemetry.add_args(ap)
    truth_ros2.add_args(ap)
    return ap


def build_physics(args, params: Params, eta0, response) -> PhysicsModel:
    """The physics model the loop integrates (sitl_plant.physics.PhysicsModel): eq. (40) here.

    The one place a second model plugs in (chosen by a CLI option)."""
    if args.physics == "rigid-body":
        return rigid_body_args.build(args, eta0)
    rigid_body_args.wind_from_args(args)  # refuses the wind options on eq. (40)
    return Plant(params, eta0, h=1.0 / args.physics_hz, response=response)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.physics_hz is None:
        args.physics_hz = rigid_body_args.default_physics_hz(args)
    if args.physics_hz < 200:
        print("sitl-plant: --physics-hz must be >= 200", file=sys.stderr)
        return 2
    bad_loss = valid_loss(args.gps_loss_at, args.gps_loss_for)
    if bad_loss is not None:
        print(f"sitl-plant: {bad_loss}", file=sys.stderr)
        return 2
    try:
        vehicle_spec = load_vehicle(args.config)
        scenario = load_scenario(args.scenario)
        signing_key = load_signing_key(args.signing_key) if args.signing_key is not None else None
    except (SpecError, OSError) as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return 2
    xi = scenario.plant.apply(vehicle_spec.xi)
    a, b, _ = vehicle_spec.offset_m
    params = Params(tuple(xi), a, b)
    x0, y0, _, psi0 = scenario.eta0
    eta0 = (x0, y0, 0.0, psi0)  # spawn on the ground below the scenario's start
    response = scenario.plant.response if scenario.plant.response is not None else vehicle_spec.response
    loop_model = VelocityLoop(response) if response.active and args.physics == "model-form" else None
    try:
        plant = build_physics(args, params, eta0, loop_model)
        params = rigid_body_args.mode_params(args, params)
    except (ValueError, RuntimeError) as exc:  # bad wind option, or the 6-DoF extra missing
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return 2
    home = vehicle_spec.home
    persona = Persona(args.autopilot)
    options = Options(
        persona=persona,
        offboard_timeout_s=args.offboard_timeout,
        failsafe=args.failsafe,
        guided_timeout_s=args.guided_timeout,
        home_alt_m=home.alt_m,
    )
    vehicle = Vehicle(options, params.steady_gain, eta0, params.xi)
    dist = scenario.disturbance
    disturbance = (lambda t: (0.0, 0.0, 0.0, 0.0)) if (args.no_disturbance or dist.is_zero) else dist.value
    noise = vehicle_spec.sensor_noise
    i = args.instance
    # PX4 SITL: MAV_SYS_ID = instance + 1 (kept within 1..255 for instances above 254)
    sysid = args.sysid if args.sysid is not None else (i % 255 + 1 if persona is Persona.PX4 else 1)
    if not 1 <= sysid <= 255:
        print(f"sitl-plant: --sysid {sysid} must be in 1..255", file=sys.stderr)
        return 2
    onboard = [UdpLink("onboard", (args.bind, 14580 + i), args.offboard_target or ("127.0.0.1", 14540 + i), sysid)]
    gcs = [] if args.no_gcs else [UdpLink("gcs", (args.bind, 18570 + i), args.gcs_target, sysid)]
    tcp_port = args.tcp_port if args.tcp_port is not None else 5760 + 10 * i
    if persona is Persona.ARDUPILOT and tcp_port:
        onboard.append(TcpServerLink("tcp", (args.bind, tcp_port), sysid))
    params_table = (
        {
            "COM_OF_LOSS_T": args.offboard_timeout,
            "NAV_RCL_ACT": {"hold": 1.0, "rtl": 2.0, "land": 3.0}[args.failsafe],
            "MAV_SYS_ID": float(sysid),
            "MIS_TAKEOFF_ALT": options.takeoff_alt_m,
            "MPC_LAND_SPEED": options.land_speed_m_s,
        }
        if persona is Persona.PX4
        else {"GUID_TIMEOUT": args.guided_timeout, "SYSID_THISMAV": float(sysid)}
    )
    config = LoopConfig(
        disturbance_clock=args.disturbance_clock,
        home=(home.lat_deg, home.lon_deg, home.alt_m),
        noise=(noise.position_m, noise.velocity_m_s, noise.yaw_rad, noise.yaw_rate_rad_s),
        seed=args.seed,
        params=params_table,
        sysid=sysid,
        gps_loss_at_s=args.gps_loss_at,
        gps_loss_for_s=args.gps_loss_for,
    )
    if signing_key is not None:
        for link_id, link in enumerate(onboard + gcs):
            link.set_signing(signing_key, link_id, allow_unsigned)
    truth = None
    try:
        for link in onboard + gcs:
            link.open()
        if args.truth_log is not None:
            truth = args.truth_log.open("w", newline="", buffering=1)
    except OSError as exc:
        print(f"sitl-plant: cannot open socket/file: {exc}", file=sys.stderr)
        for link in onboard + gcs:
            link.close()
        return 2
    truth_pub = None
    if truth_telemetry.wanted(args):
        vid = args.vehicle_id or truth_telemetry.default_vehicle_id(i)
        if not truth_telemetry.valid_vehicle_id(vid):
            print(f"sitl-plant: --vehicle-id {vid!r}: use letters, digits, '_', '-' or '.'", file=sys.stderr)
            return 2
        truth_pub = truth_telemetry.TruthPublisher(vid, args.zenoh_connect, args.zenoh_listen, args.zenoh_config).open()
    truth_pub = truth_ros2.attach(args, truth_pub)  # --ros2: the truth as ROS 2 messages too
    batch = None if (args.no_disturbance or dist.is_zero) else (lambda ts: dist.value(np.asarray(ts)))
    loop = SimLoop(
        plant, vehicle, disturbance, onboard, gcs, WallClock(args.speedup), config, truth, batch, truth_sink=truth_pub
    )

    def _stop(signum, frame):
        loop.stop()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    ports = ", ".join(f"{link.name} {link.bind_addr[1]}" for link in onboard + gcs)
    print(
        f"sitl-plant: {persona.value} persona, instance {i}, speedup {args.speedup:g}, "
        f"{'6-DoF rigid body' if args.physics == 'rigid-body' else 'xi from ' + str(vehicle_spec.source)}"
        f" + scenario {scenario.name}"
        f"{'; autopilot response model on' if loop_model else ''}"
        f"{'; MAVLink 2 signing on' if signing_key is not None else ''}; listening on {ports}",
        flush=True,
    )
    try:
        loop.run(until_s=args.duration)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        loop.print_summary()
        if truth_pub is not None:
            truth_pub.close()
            print("sitl-plant truth telemetry: " + json.dumps(truth_pub.summary()), file=sys.stderr, flush=True)
        for link in onboard + gcs:
            link.close()
        if truth is not None:
            truth.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
