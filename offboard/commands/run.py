"""`offboard run`: fly a scenario on a vehicle over MAVLink (SITL plant, PX4 or ArduPilot).

Two terminals:  `sitl-plant`  then  `offboard run --arm --controller adaptive_mod --report results/flight`.
The companion arms only with --arm and engages a vehicle already armed or in OFFBOARD/GUIDED only with
--takeover; before anything moves it checks the start (--max-start-distance, the floor, the geofence).
Exit status: 0 flown and handed back, 2 bad input file or argument (URL included), 3 no vehicle, no telemetry
stream, another companion on the link, or vehicle heartbeat lost, 4 pilot/failsafe took over, 5 the vehicle
refused a step, 6 refused to start (no --arm,
no --takeover, start checks; the vehicle untouched), 7 safety stop (geofence, --stale-limit) ended in a
hold, 8 internal error ended in a hold, 9 navigation lost (the autopilot's position invalid, its GPS fix
lost or its accuracy past --max-position-error) ended in a hold, 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flightspec import SpecError, load_scenario
from flightspec.drain import DrainQueue
from flightspec.scenario import lifted
from flightspec.signing import load_signing_key
from offboard.clock import MonotonicClock
from offboard.commands import run_live
from offboard.commands.output_dir import add_force_argument, check_writable
from offboard.commands.report import write_flight_stub
from offboard.commands.solver_option import add_solver_argument, apply_solver
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.controllers import FLIGHT_CONTROLLERS, ControllerKind, ControlStack
from offboard.controllers.approach import ApproachLaw
from offboard.controllers.guard import GuardedStack
from offboard.controllers.velocity_bias import BiasCorrectedStack
from offboard.faults import install_from_env, wrap_stack_from_env
from offboard.flight.safety import SafetyLimits, SafetyMonitor
from offboard.link import codec
from offboard.link.connection import LinkError, MavlinkConnection, parse_url
from offboard.link.params import GuidedTimeout
from offboard.link.session import Autopilot, LinkSetupError, VehicleSession
from offboard.link.setup import (
    LinkLock,
    Refused,
    establish,
    link_summary,
    lock_dir,
    url_lock_key,
    vehicle_lock_key,
    with_link_delay,
)
from offboard.loop import FlightLoop, LoopSettings, StopReason
from offboard.progress import Progress, build_note, solver_step
from offboard.telemetry import schema as telemetry_schema
from offboard.telemetry.live import LiveOutputs, add_live_args
from offboard.telemetry.session import ZenohOptions, add_zenoh_args, describe
from offboard.telemetry.sink import NullSink
from offboard.telemetry.zenoh_sink import ZenohSink

DEFAULT_SCENARIO = DEFAULT_CONFIG.parent / "scenarios" / "paper.toml"
COMPANION_PORT_BASE = 14540  # PX4 SITL: the vehicle of instance I sends its offboard link to 14540+I
EXIT_NO_VEHICLE = 3


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="fly a scenario on a vehicle over MAVLink",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        default=None,
        help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or serial:DEV[:BAUD] "
        "(default udpin:0.0.0.0:14540+INSTANCE)",
    )
    p.add_argument("--instance", type=int, default=0, metavar="I", help="PX4 SITL instance number (default 0)")
    p.add_argument(
        "--autopilot",
        choices=("auto", "px4", "ardupilot"),
        default="auto",
        help="expected autopilot; auto takes it from the heartbeat",
    )
    p.add_argument(
        "--controller",
        choices=FLIGHT_CONTROLLERS,
        default="adaptive_mod",
        help="what flies: the NMPC alone (nominal), with the adaptive law, with the momentum "
        "observer (mod), or both (adaptive_mod, the paper's final controller)",
    )
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML (default: paper)")
    p.add_argument(
        "--trajectory",
        type=Path,
        default=None,
        metavar="CSV",
        help="fly this CSV of t_s,x_m,y_m,z_m,yaw_rad (ENU) instead of the scenario's reference "
        "(default: the scenario's own reference)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="scenario seconds to fly (default: the scenario's duration)",
    )
    p.add_argument(
        "--takeoff-alt",
        type=float,
        default=None,
        metavar="M",
        help="climb to this height above home first (default: the start's height)",
    )
    p.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="DIR",
        help="write results.json, CSV, PNGs there (default: no report); refused if DIR holds an "
        "earlier report, unless --force",
    )
    add_force_argument(p)
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="vehicle/controller TOML")
    p.add_argument(
        "--land", action="store_true", help="land at the end (and on a stop) instead of holding; waits for the disarm"
    )
    p.add_argument(
        "--arm", action="store_true", help="let the companion arm the vehicle (it never arms without this flag)"
    )
    p.add_argument(
        "--takeover",
        action="store_true",
        help="engage a vehicle that is already armed or in OFFBOARD/GUIDED (refused otherwise)",
    )
    p.add_argument(
        "--max-start-distance",
        type=float,
        default=10.0,
        metavar="M",
        help="refuse when the scenario's start is farther than this from the vehicle (default 10 m)",
    )
    p.add_argument(
        "--min-altitude",
        type=float,
        default=None,
        metavar="M",
        help="no command descends below this height (default: the vehicle file's [safety] min_altitude_m, 0.5 m)",
    )
    p.add_argument(
        "--no-lift",
        action="store_true",
        help="fly a scenario whose start is below the safe altitude ([safety] safe_altitude_m, 2.5 m) "
        "where it is, instead of lifting it, reference and all, to that altitude",
    )
    p.add_argument(
        "--max-position-error",
        type=float,
        default=None,
        metavar="M",
        help="stop and hold when the autopilot reports its horizontal position invalid, its GPS fix lost, "
        "or its accuracy worse than this (default: the vehicle file's [safety] max_position_error_m, 2 m)",
    )
    p.add_argument(
        "--stale-limit",
        type=float,
        default=2.0,
        metavar="S",
        help="telemetry stale this long while heartbeats arrive -> stop and hold (default 2 s)",
    )
    p.add_argument(
        "--ready-timeout",
        type=float,
        default=90.0,
        metavar="S",
        help="wait this long for a booting autopilot to be ready to arm (default 90 s)",
    )
    p.add_argument(
        "--vehicle-id", default=None, help="telemetry key chunk for this vehicle (default v<INSTANCE>, as sitl-plant)"
    )
    p.add_argument(
        "--telemetry",
        choices=("zenoh", "off"),
        default="zenoh",
        help="publish every control step over Zenoh (default) or not",
    )
    p.add_argument(
        "--telemetry-prefix", default=telemetry_schema.DEFAULT_PREFIX, help="telemetry key prefix (default %(default)s)"
    )
    p.add_argument(
        "--telemetry-queue",
        type=int,
        default=64,
        metavar="N",
        help="steps buffered for the publisher thread; the oldest is dropped when full",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="S",
        help="match `sitl-plant --speedup S`: periods and timeouts run S times faster",
    )
    p.add_argument(
        "--quiet-streams",
        action="store_true",
        help="ask the vehicle to stop, on this link, the streams the companion does not read "
        "(ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, ODOMETRY, ALTITUDE, VFR_HUD, "
        "POSITION_TARGET_LOCAL_NED): less to parse here and to send there. Not when a "
        "ground station shares this link through a router: it would lose them too",
    )
    p.add_argument(
        "--stale-after",
        type=float,
        default=0.3,
        metavar="S",
        help="telemetry older than this -> zero velocity (default 0.3 s)",
    )
    p.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="vehicle heartbeat silent this long -> stop (default 3 s)",
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=15.0,
        metavar="S",
        help="wait this long (wall seconds) for the vehicle's first heartbeat (default 15 s)",
    )
    p.add_argument(
        "--stream-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="wait this long (wall seconds) for the position and attitude streams (default 60 s: "
        "ArduPilot sends position only once its EKF has an origin)",
    )
    p.add_argument("--sysid", type=int, default=1, help="companion MAVLink system id (default 1)")
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key (64 hex chars or 32 raw bytes), as given to the vehicle (default: unsigned)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures of the report")
    p.add_argument(
        "--realtime",
        type=int,
        nargs="?",
        const=10,
        default=None,
        metavar="PRIO",
        help="run the loop under SCHED_FIFO at PRIO (default 10), as a companion computer "
        "would; needs CAP_SYS_NICE, otherwise a warning and normal scheduling",
    )
    add_solver_argument(p)
    add_zenoh_args(p)
    add_live_args(p)
    run_live.add_args(p)
    p.set_defaults(func=main)


def _check(args) -> None:
    def positive(name, value):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SpecError(f"--{name}: must be a positive number, got {value}")

    positive("duration", args.duration)
    positive("speedup", args.speedup)
    positive("stale-after", args.stale_after)
    positive("heartbeat-timeout", args.heartbeat_timeout)
    positive("connect-timeout", args.connect_timeout)
    positive("stream-timeout", args.stream_timeout)
    positive("max-start-distance", args.max_start_distance)
    positive("stale-limit", args.stale_limit)
    positive("max-position-error", args.max_position_error)
    positive("ready-timeout", args.ready_timeout)
    if args.min_altitude is not None and not (math.isfinite(args.min_altitude) and 0 <= args.min_altitude <= 100):
        raise SpecError(f"--min-altitude: must be within 0-100 m, got {args.min_altitude}")
    if args.takeoff_alt is not None and not (math.isfinite(args.takeoff_alt) and 0.5 <= args.takeoff_alt <= 100):
        raise SpecError(f"--takeoff-alt: must be within 0.5-100 m, got {args.takeoff_alt}")
    if not 0 <= args.instance < 1000:
        raise SpecError(f"--instance: must be 0-999, got {args.instance}")
    if args.connect is not None:
        try:
            parse_url(args.connect)
        except ValueError as exc:
            raise SpecError(f"--connect: {exc}") from None
    if args.vehicle_id is None:
        args.vehicle_id = telemetry_schema.default_vehicle_id(args.instance)
    try:
        telemetry_schema.check_vehicle_id(args.vehicle_id)
        telemetry_schema.check_prefix(args.telemetry_prefix)
    except telemetry_schema.SchemaError as exc:
        raise SpecError(f"--vehicle-id/--telemetry-prefix: {exc}") from None
    if args.telemetry_queue < 1:
        raise SpecError(f"--telemetry-queue: must be >= 1, got {args.telemetry_queue}")
    if args.report is not None:
        check_writable(args.report, "--report", args.force)
    run_live.check(args)


def main(args: argparse.Namespace) -> int:
    _check(args)
    config = apply_solver(load_config(args.config), args)
    scenario = load_scenario(args.scenario, trajectory=args.trajectory)
    url = args.connect or f"udpin:0.0.0.0:{COMPANION_PORT_BASE + args.instance}"
    kind = ControllerKind(args.controller)
    duration = args.duration if args.duration is not None else scenario.duration_s
    limits = _safety_limits(args, config, scenario)
    clock = MonotonicClock(args.speedup)

    lines = LogLines()

    def log(text: str) -> None:
        lines(f"[{clock.now():8.2f}] {text}")

    start_z = scenario.eta0[2]
    lift_m = 0.0 if args.no_lift else max(0.0, limits.safe_altitude_m - start_z)
    if lift_m:
        # every height here is the autopilot's estimate, which can sit a metre off the truth: a start
        # as low as the paper's 1 m may be on the ground (docs/autopilots.md, section 4)
        scenario = lifted(scenario, lift_m)
        log(
            f"the scenario starts at {start_z:g} m, below the safe altitude {limits.safe_altitude_m:g} m: lifted by "
            f"{lift_m:g} m, reference and all (--no-lift keeps it)"
        )
    _check_start_in_fence(args, config, scenario, limits, lift_m)
    # a start lower than the safe altitude is reached from above: up, across, then down to it
    takeoff_alt = args.takeoff_alt if args.takeoff_alt is not None else max(scenario.eta0[2], limits.safe_altitude_m)

    wiring = None
    if args.live:  # the stack tracks the live reference, built once on it (never reset between inputs)
        wiring, scenario = run_live.LiveWiring.build(args, config, scenario, limits, log)
    progress = Progress()
    stack, injected = _build_stack(kind, config, scenario, log, progress)
    settings = LoopSettings(
        rate_hz=config.controller.rate_hz,
        duration_s=duration,
        start_eta=tuple(scenario.eta0),
        takeoff_alt_m=takeoff_alt,
        stale_after_s=args.stale_after,
        heartbeat_timeout_s=args.heartbeat_timeout,
        land=args.land,
        arm=args.arm,
        takeover=args.takeover,
        ready_timeout_s=args.ready_timeout,
        vehicle_id=str(args.vehicle_id),
        quiet_streams=codec.UNREAD_STREAMS if args.quiet_streams else (),
        max_position_error_m=(
            args.max_position_error
            if args.max_position_error is not None
            else config.vehicle.safety.max_position_error_m
        ),
        # with a report, the rows go to disk as they come: O(1) memory however long the flight
        trace_spool=(str(Path(args.report) / f"{kind.value}.csv.part") if args.report is not None else None),
    )
    expected = None if args.autopilot == "auto" else Autopilot(args.autopilot)
    signing_key = load_signing_key(args.signing_key) if args.signing_key is not None else None
    connection = MavlinkConnection(url, source_system=args.sysid, signing_key=signing_key, log=log)
    session = VehicleSession(connection, clock, autopilot=expected, log=log)
    sink = _make_sink(args, config, scenario, url, duration, log)
    live = LiveOutputs.open(args, scenario, duration, config.controller.rate_hz, log, zenoh_sink=sink)
    if wiring is not None:
        wiring.open(getattr(sink, "session", None))
    log(
        f"offboard run: {kind.value} on {scenario.name} for {duration:g} s, link {url}"
        + (f", speedup {args.speedup:g}" if args.speedup != 1 else "")
    )
    lock = LinkLock()
    try:
        lock.claim_url(url)  # before opening: a second listener on the port would take the telemetry
        session.open()
    except (LinkError, LinkSetupError) as exc:
        print(f"offboard: error: {exc}", file=sys.stderr, flush=True)
        live.close(), sink.close()
        if wiring is not None:
            wiring.close()
        lock.release()
        return EXIT_NO_VEHICLE
    applied = guided = None
    try:
        try:
            with progress.step(
                f"waiting for the vehicle's heartbeat and streams on {url}",
                detail=f"up to {args.connect_timeout:g} s, --connect-timeout",
            ):
                link = establish(
                    session,
                    lock,
                    connect_timeout_s=args.connect_timeout * args.speedup,
                    stream_rate_hz=settings.stream_rate_hz,
                    stream_timeout_s=args.stream_timeout * args.speedup,
                    log=log,
                    refuse=lambda ses: SafetyMonitor.engage_refusal(
                        ses.armed, ses.mode, ses.autopilot.tracking_mode, settings.arm, settings.takeover
                    ),
                )
        except Refused as exc:  # decided on the heartbeat: nothing was requested or sent
            log(f"refused to start: {exc}")
            print(f"offboard: not engaged: refused to start: {exc}", file=sys.stderr, flush=True)
            return StopReason.NOT_ENGAGED.value
        except LinkSetupError as exc:
            print(f"offboard: error: {exc}", file=sys.stderr, flush=True)
            return EXIT_NO_VEHICLE
        rtt_s = None if link.rtt_ms is None else link.rtt_ms / 1e3  # the set-up's own TIMESYNC median
        config, changed = _account_for_link(config, rtt_s, log)
        if changed:
            stack, injected = _build_stack(kind, config, scenario, log, progress)
        ctrl = config.controller
        approach = ApproachLaw(
            config.vehicle.xi,
            config.vehicle.offset_m[:2],
            ctrl.K_o,
            ctrl.dt,
            ctrl.mu_max,
            # the vehicle file's autopilot, not [controller.prediction]: that tunes the
            # NMPC's prediction, while this simple law is only slowed for a vehicle that
            # is itself slow to answer; a measured link round trip is known exactly
            belief=config.vehicle.response,
            delay_margin=ctrl.observer_delay_margin,
            link_s=ctrl.link_round_trip_s,
        )
        if rtt_s is not None:  # a state is half a round trip old when it arrives (TIMESYNC cannot split it)
            settings = replace(settings, telemetry_latency_s=rtt_s / 2)
        loop = FlightLoop(
            clock,
            session,
            stack,
            live.tee(sink),
            settings,
            ctrl.mu_max,
            approach,
            log=log,
            safety=SafetyMonitor(limits),
            live=wiring.control if wiring is not None else None,
        )
        guided = _lower_guided_timeout(args, config, session, url, log)
        if args.report is not None:  # for `offboard report` if this process never gets to write its own
            write_flight_stub(args.report, _report_meta(args, config, url, session) | {"mu_max": ctrl.mu_max})
        applied = _follow_applied_disturbance(args, sink, log)
        if args.realtime is not None:
            _realtime(args.realtime, log)
        previous = _install_signals(loop, log)
        started = time.monotonic()
        lines.start_thread()  # while it flies, no print may hold a control period
        try:
            result = loop.run()
        finally:
            lines.stop_thread()
            _restore_signals(previous)
    finally:
        if guided is not None:
            guided.restore()  # normal end, Ctrl-C, error stop: the vehicle's own value back
        session.close()
        if wiring is not None:
            wiring.close()
        live.close()
        lock.release()
        sink.close()
        if isinstance(sink, ZenohSink):
            log(f"telemetry: {sink.summary()}")
    wall_s = time.monotonic() - started
    if isinstance(sink, ZenohSink):
        result.timing["telemetry"] = sink.counters()  # -> results.json with --report
    if injected is not None:
        result.timing["injected_solver_failures"] = injected.failed
    result.timing["guard"] = stack.report()
    result.timing["link"] = link_summary(link, session)  # -> results.json with --report
    result.timing["navigation"] = loop.watch.nav.summary()
    for line in session.peers.spoofed_summary():
        log(f"warning: {line} (ignored)")
    if guided is not None:
        result.timing["link"]["guided_timeout"] = guided.report
    _summary(result, connection, log)
    if args.report is not None:
        heard = applied is not None and len(applied) > 0
        if heard:  # every sample has arrived now: d_true at each row's t on the shared scenario clock
            rows = result.trace.rows
            rows["d_true"] = [np.asarray(applied.at(t) or [math.nan] * 4, float) for t in rows["t"]]
        try:
            with progress.step("writing the report" + ("" if args.no_figures else " and figures")):
                _write_report(args, result, config, scenario, url, session, wall_s, log, heard)
        except OSError as exc:  # a full disk costs the report, never the exit status of the flight
            print(f"offboard: error: cannot write the report to {args.report}: {exc}", file=sys.stderr, flush=True)
    if result.exit_code:
        print(
            f"offboard: {result.reason.name.lower().replace('_', ' ')}: {result.message}", file=sys.stderr, flush=True
        )
    return result.exit_code


def _build_stack(kind, config, scenario, log, progress):
    with solver_step(progress, config.controller.solver) as outcome:
        stack = ControlStack(kind, config.vehicle, config.controller, scenario.reference)
        stack.step(0.0, np.asarray(scenario.eta0, float), np.zeros(4))  # warm the solver before the clock matters
        stack.reset()
        outcome.text = build_note(stack.nmpc.solver)
    try:
        injected = install_from_env(stack, log)  # test-only (offboard/faults.py); None in normal use
        guarded = GuardedStack(stack, log=log)  # never keep limit-cycling (controllers/guard.py)
        if config.controller.velocity_bias_tau_s > 0:  # the velocity the position moves with (velocity_bias.py)
            guarded = BiasCorrectedStack(guarded, config.controller.velocity_bias_tau_s)
        return wrap_stack_from_env(guarded, log), injected  # test-only: OFFBOARD_TEST_RAISE
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _account_for_link(config, rtt_s, log):
    """A measured round trip joins the dead time the controller predicts over, unless the file fixes it
    with [controller.prediction]. -> (config, whether it changed)."""
    response = with_link_delay(config.vehicle.response, rtt_s, config.controller.dt)
    if response is None:
        return config, False
    if config.controller.prediction is not None:
        log(
            f"link round trip {rtt_s * 1e3:.0f} ms measured; [controller.prediction] in the config fixes the "
            "dead time, so it is not added"
        )
        return config, False
    log(
        f"link round trip {rtt_s * 1e3:.0f} ms added to the dead time the controller predicts over: "
        f"{[round(d, 3) for d in response.dead_time_s]} s"
    )
    return replace(config, controller=replace(config.controller, link_round_trip_s=rtt_s)), True


def _safety_limits(args, config, scenario) -> SafetyLimits:
    """The vehicle file's [safety] with the command line's overrides; a start below the floor is
    refused here, before any socket opens."""
    spec = config.vehicle.safety
    floor = args.min_altitude if args.min_altitude is not None else spec.min_altitude_m
    where = "--min-altitude" if args.min_altitude is not None else f"{config.source}: [safety] min_altitude_m"
    if scenario.eta0[2] < floor:
        raise SpecError(
            f"{args.scenario}: initial.eta: the start is at {scenario.eta0[2]:g} m, below the minimum "
            f"altitude {floor:g} m ({where}); raise the start or lower the floor"
        )
    if args.takeoff_alt is not None and args.takeoff_alt < floor:
        raise SpecError(f"--takeoff-alt: {args.takeoff_alt:g} m is below the minimum altitude {floor:g} m ({where})")
    return SafetyLimits(
        min_altitude_m=floor,
        safe_altitude_m=max(spec.safe_altitude_m, floor),
        geofence=spec.geofence,
        max_start_distance_m=args.max_start_distance,
        stale_limit_s=args.stale_limit,
    )


def _check_start_in_fence(args, config, scenario, limits: SafetyLimits, lifted_by_m: float) -> None:
    """The start (lifted or not) inside the vehicle file's geofence, checked before any socket opens."""
    fence = limits.geofence
    if fence is not None and not fence.contains(scenario.eta0[:3]):
        lift = f", lifted by {lifted_by_m:g} m (--no-lift flies it where it is)," if lifted_by_m else ""
        raise SpecError(
            f"{args.scenario}: initial.eta {list(scenario.eta0[:3])}{lift} is outside the geofence of "
            f"{config.source} ({fence.describe()})"
        )


class LogLines:
    """The log's lines: printed at once, or, while the flight loop runs, by their own thread (order
    kept), so a stdout that blocks (a file under disk writeback, a slow terminal or pipe) never holds
    a control period. Outside the loop every line is printed before the call returns, so the
    errors printed to stderr afterwards still come after them."""

    def __init__(self, write=None):
        self._write = write or _print_line
        self._queue: DrainQueue | None = None

    def __call__(self, line: str) -> None:
        queue = self._queue
        if queue is None:
            self._write(line)
        else:
            queue.put(line)

    def start_thread(self) -> None:
        self._queue = DrainQueue(self._write, 100_000, "offboard-log")
        self._queue.start()

    def stop_thread(self, timeout_s: float = 10.0) -> None:
        queue, self._queue = self._queue, None
        if queue is None:
            return
        queue.close(timeout_s)
        for line in queue.items():  # put after its thread had finished (a signal handler's line)
            self._write(line)


def _print_line(text: str) -> None:
    """stdout may be a pipe the reader closed: the flight goes on (the events keep the text)."""
    try:
        print(text, flush=True)
    except (BrokenPipeError, ValueError, OSError):
        try:  # point fd 1 at /dev/null so the interpreter's exit flush does not fail either
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass


def _make_sink(args, config, scenario, url, duration, log):
    """The telemetry sink; never fails the flight (ZenohSink warns once and counts instead)."""
    if args.telemetry == "off":
        return NullSink()
    c = config.controller
    running = {
        "vehicle_id": args.vehicle_id,
        "controller": args.controller,
        "scenario": str(args.scenario),
        "scenario_name": scenario.name,
        "config": str(args.config),
        "link": url,
        "instance": args.instance,
        "duration_s": duration,
        "speedup": args.speedup,
        "rate_hz": c.rate_hz,
        "horizon_steps": c.horizon_steps,
        "cost": c.cost,
        "solver": c.solver,
        "mu_max": list(c.mu_max),
        "xi": list(config.vehicle.xi),
    }
    opts = ZenohOptions.from_args(args)
    sink = ZenohSink(
        args.vehicle_id, opts, prefix=args.telemetry_prefix, queue_size=args.telemetry_queue, running_config=running
    ).open()
    if sink.unavailable is None:
        log(f"telemetry: zenoh {args.telemetry_prefix}/{args.vehicle_id}/** ({describe(opts)})")
    return sink


def _realtime(priority: int, log) -> None:
    """SCHED_FIFO for this process: the loop sleeps most of each period, so it cannot starve the
    machine, but batch work no longer preempts it (on a loaded host that sets the loop's p99)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        log(f"real-time scheduling: SCHED_FIFO priority {priority}")
    except (AttributeError, OSError, ValueError) as exc:
        log(f"warning: --realtime ignored ({exc}); running with normal scheduling")


def _lower_guided_timeout(args, config, session, url, log):
    """ArduPilot: GUID_TIMEOUT set to the vehicle file's [safety] guided_timeout_s for the flight."""
    wanted = config.vehicle.safety.guided_timeout_s
    if wanted is None or session.autopilot is not Autopilot.ARDUPILOT:
        return None
    key = vehicle_lock_key(session.vehicle_address) or url_lock_key(url)
    guided = GuidedTimeout(session, wanted, lock_dir() / f"{key}-sys{session.target_system}.guid_timeout.json", log=log)
    guided.timeout_s *= args.speedup  # the session's clock runs at the speedup
    guided.lower()
    return guided


def _install_signals(loop: FlightLoop, log):
    count = {"n": 0}

    def handler(signum, frame):
        count["n"] += 1
        if count["n"] > 1:
            raise KeyboardInterrupt  # second signal: give up on the orderly stop
        log(f"{signal.Signals(signum).name}: stopping (zero velocity, hold); again to abort")
        loop.request_stop()

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(previous) -> None:
    for sig, h in previous.items():
        signal.signal(sig, h)


def _summary(result, connection, log) -> None:
    t = result.timing
    stats = connection.stats
    log(f"stopped: {result.reason.name.lower()} - {result.message}")
    log(
        f"track steps {t['track_steps']}, "
        f"loop median {t['loop_ms']['median']:.2f} ms p99 {t['loop_ms']['p99']:.2f} ms, "
        f"deadline misses {t['deadline_misses']}, telemetry age p99 {t['telemetry_age_ms']['p99']:.1f} ms, "
        f"stale steps {t['stale_steps']}; link: {stats.received} received, {stats.garbage} garbage, "
        f"{stats.sent} sent, {stats.kernel_drops} dropped by the kernel"
    )
    if len(result.trace):
        from offboard.experiment.metrics import summarize

        m = summarize(result.trace, (np.inf,) * 4)
        after = m["pos_rmse_after_10s_m"]
        log(
            f"position RMSE {m['pos_rmse_m']:.3f} m, "
            + (f"after 10 s {after:.3f} m" if math.isfinite(after) else "no RMSE after 10 s (flight shorter)")
        )


def _follow_applied_disturbance(args, sink, log):
    """With a report and Zenoh telemetry: hear the plant's applied d (sitl/<id>/disturbance, on the scenario
    clock) so the report plots it against the estimates. A real vehicle publishes nothing: d stays NaN."""
    from offboard.telemetry.truth import AppliedDisturbance

    if args.report is None or not isinstance(sink, ZenohSink) or sink.session is None:
        return None
    try:
        applied = AppliedDisturbance(str(args.vehicle_id)).start(sink.session)
    except Exception as exc:  # noqa: BLE001 - never fails the flight
        log(f"telemetry: not following the applied disturbance ({exc})")
        return None
    return applied


def _report_meta(args, config, url, session) -> dict:
    return {
        "command": "offboard run",
        "scenario": str(args.scenario),
        "config": str(args.config),
        "cost": config.controller.cost,
        "solver": config.controller.solver,
        "link": url,
        "autopilot": session.autopilot.value if session.autopilot else None,
        "speedup": args.speedup,
    }


def _write_report(args, result, config, scenario, url, session, wall_s, log, heard_d: bool = False) -> None:
    from offboard.experiment.report import write_report

    name = result.trace.controller
    extra = dict(result.timing)
    extra["stop_reason"] = result.reason.name.lower()
    extra["stop_message"] = result.message
    meta = _report_meta(args, config, url, session) | {
        "wall_s": round(wall_s, 2),
        "d_true": (
            "applied by the plant (sitl/<id>/disturbance), on the scenario clock"
            if heard_d
            else "unknown to the controller (NaN)"
        ),
        "events": result.events[-200:],
    }
    figures = not args.no_figures and len(result.trace) > 1
    write_report(
        args.report, {name: result.trace}, config.controller.mu_max, meta, extra={name: extra}, figures=figures
    )
    log(f"report: {args.report}/results.json")
