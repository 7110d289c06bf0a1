"""The scenario file: reference, disturbance, duration, initial state and an optional
[plant] override of xi (the truth may differ from what the controller believes)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flightspec.autopilot import ResponseSpec
from flightspec.disturbance import AXES, Disturbance
from flightspec.reader import Section, SpecError, load_toml
from flightspec.reference import Reference, TangentYaw
from flightspec.signals import MinJerkPath, Piecewise, SignOf, Sine, SineSum, Tapered, raised
from flightspec.trajectory import load_csv_trajectory, with_trajectory
from flightspec.vehicle import N_XI, SensorNoise, parse_noise, parse_response

REFERENCE_KINDS = ("sinusoid", "hover", "lemniscate", "waypoints", "multisine", "csv")
DISTURBANCE_KINDS = ("constant", "sine", "piecewise", "sign")


@dataclass(frozen=True)
class PlantOverride:
    """How the simulated truth departs from the vehicle file: xi replaced or scaled."""

    xi: tuple[float, ...] | None = None
    xi_scale: tuple[float, ...] | None = None
    response: ResponseSpec | None = None  # [plant.autopilot_response] replaces the vehicle's
    sensor_noise: SensorNoise | None = None  # [plant.sensor_noise] replaces the vehicle's

    def apply(self, xi: tuple[float, ...]) -> tuple[float, ...]:
        if self.xi is not None:
            return self.xi
        if self.xi_scale is not None:
            return tuple(a * s for a, s in zip(xi, self.xi_scale))
        return xi


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    description: str
    duration_s: float
    eta0: tuple[float, float, float, float]
    nu0: tuple[float, float, float, float]
    reference: Reference
    disturbance: Disturbance
    plant: PlantOverride
    source: str


def _sines(sec: Section, key: str) -> tuple[Sine, ...]:
    return tuple(
        Sine(t.number("amplitude"), t.number("freq_rad_s"), t.number("phase_rad", 0.0))
        for t in _finished(sec.sections(key))
    )


def _finished(sections: list[Section]):
    for s in sections:
        yield s
        s.finish()


def _sine_sum(sec: Section) -> SineSum:
    out = SineSum(sec.number("offset", 0.0), _sines(sec, "terms"))
    sec.finish()
    return out


def _parse_reference(sec: Section, duration_s: float) -> tuple[Reference, tuple | None]:
    """The reference, and the start eta a CSV trajectory implies (None for the others)."""
    kind = sec.string("kind", choices=REFERENCE_KINDS)
    if kind == "csv":
        # `file` is relative to the scenario file; errors name the CSV's line and column
        try:
            traj = load_csv_trajectory(Path(sec.source).parent / sec.string("file"))
        except SpecError as exc:  # name the scenario and its key too, then the CSV's line
            raise sec.error("file", str(exc)) from None
        sec.finish()
        return traj.reference, traj.start_eta
    if kind == "multisine":
        ref = _parse_multisine(sec, duration_s)
    elif kind == "sinusoid":
        axes = [_sine_sum(sec.section(a)) for a in ("x", "y", "z")]
        yaw = _parse_yaw(sec.section("yaw", optional=True))
        ref = Reference(*axes, yaw)
    elif kind == "hover":
        x, y, z = sec.vector("position_m", 3)
        ref = Reference(SineSum(x), SineSum(y), SineSum(z), SineSum(sec.number("yaw_rad", 0.0)))
    elif kind == "lemniscate":
        cx, cy, cz = sec.vector("center_m", 3)
        half = sec.number("half_width_m", positive=True)
        w = 2 * math.pi / sec.number("period_s", positive=True)
        ref = Reference(
            SineSum(cx, (Sine(half, w),)),
            SineSum(cy, (Sine(half / 2, 2 * w),)),
            SineSum(cz),
            _parse_yaw(sec.section("yaw", optional=True)),
        )
    else:
        times = sec.vector("times_s")
        if len(times) < 2 or any(b <= a for a, b in zip(times, times[1:])):
            raise sec.error("times_s", "needs at least 2 strictly increasing times")
        points = sec.raw("points")
        if (
            not isinstance(points, list)
            or len(points) != len(times)
            or not all(isinstance(p, list) and len(p) == 4 for p in points)
        ):
            raise sec.error("points", f"expected {len(times)} points of [x, y, z, yaw_rad]")
        try:
            arr = np.array(points, dtype=float)
        except (TypeError, ValueError):
            raise sec.error("points", "every point must hold 4 numbers") from None
        if not np.all(np.isfinite(arr)):
            raise sec.error("points", "must be finite")
        arr[:, 3] = np.unwrap(arr[:, 3])
        ref = Reference(*(MinJerkPath(times, tuple(arr[:, i])) for i in range(4)))
    sec.finish()
    return ref, None


def _multisine_axis(
    offset: float,
    freqs: tuple[float, ...],
    max_rate: float,
    max_excursion: float,
    ramp_s: float,
    end_s: float,
    max_accel: float = math.inf,
    max_jerk: float = math.inf,
) -> Tapered:
    """Equal-velocity sines A_i = c / w_i with Schroeder phases (low crest factor), faded in and
    out, with c as large as the limits allow: the peak rate and excursion over the whole flight,
    found on a grid fine enough (w_max dt <= 0.05) that a peak is under-read by < 0.2 %, are
    99 % of max_rate and max_excursion (or of max_accel / max_jerk, an autopilot's limits, when
    they bind first: an excitation beyond them identifies the limiter, not the vehicle)."""
    n = len(freqs)
    if n == 0:
        return Tapered(SineSum(offset), ramp_s, end_s)
    unit = Tapered(
        SineSum(0.0, tuple(Sine(1.0 / w, w, -math.pi * k * (k - 1) / n) for k, w in enumerate(freqs, start=1))),
        ramp_s,
        end_s,
    )
    t = np.linspace(0.0, end_s, int(end_s * max(freqs) / 0.05) + 2)
    peak_rate = float(np.max(np.abs(unit.derivative(t, 1))))
    peak_excursion = float(np.max(np.abs(unit.derivative(t, 0))))
    peak_accel = float(np.max(np.abs(unit.derivative(t, 2))))
    peak_jerk = float(np.max(np.abs(unit.derivative(t, 3))))
    c = 0.99 * min(max_rate / peak_rate, max_excursion / peak_excursion, max_accel / peak_accel, max_jerk / peak_jerk)
    terms = tuple(Sine(s.amplitude * c, s.freq_rad_s, s.phase_rad) for s in unit.inner.terms)
    return Tapered(SineSum(offset, terms), ramp_s, end_s)


def _parse_multisine(sec: Section, duration_s: float) -> Reference:
    """Excitation around hover for `offboard identify`: per-axis sums of sines at distinct
    frequencies, amplitudes derived from the speed and excursion limits, faded in and out."""
    center = sec.vector("center_m", 3)
    yaw0 = sec.number("yaw_rad", 0.0)
    ramp = sec.number("ramp_s", 3.0, positive=True)
    if 2 * ramp > duration_s:
        raise sec.error("ramp_s", f"fade in + fade out (2 x {ramp:g} s) must fit in duration_s = {duration_s:g} s")
    speed = sec.vector("max_speed_m_s", 3, positive=True)
    excursion = sec.vector("max_excursion_m", 3, positive=True)
    yaw_rate = sec.number("max_yaw_rate_rad_s", positive=True)
    yaw_excursion = sec.number("max_yaw_excursion_rad", positive=True, max=math.pi)
    # optional: an autopilot's acceleration / jerk limits (x, y, z) the excitation must stay inside
    accel = sec.vector("max_accel_m_s2", 3, positive=True) if "max_accel_m_s2" in sec.data else (math.inf,) * 3
    jerk = sec.vector("max_jerk_m_s3", 3, positive=True) if "max_jerk_m_s3" in sec.data else (math.inf,) * 3
    fsec = sec.section("freqs_rad_s")
    names = ("x", "y", "z", "yaw")
    freqs = {a: fsec.vector(a, None, (), positive=True) for a in names}
    fsec.finish()
    resolution = 2 * math.pi / duration_s
    seen: list[tuple[float, str]] = []
    for a in names:
        for w in freqs[a]:
            for w2, a2 in seen:
                if abs(w - w2) < resolution:
                    raise fsec.error(
                        a,
                        f"{w:g} rad/s is within the resolution 2 pi / duration_s = "
                        f"{resolution:.3g} rad/s of {w2:g} rad/s on {a2}: every frequency "
                        "must be distinct, or the fit cannot tell the axes (or terms) apart",
                    )
            seen.append((w, a))
    limits = {
        "x": (speed[0], excursion[0], ramp, duration_s, accel[0], jerk[0]),
        "y": (speed[1], excursion[1], ramp, duration_s, accel[1], jerk[1]),
        "z": (speed[2], excursion[2], ramp, duration_s, accel[2], jerk[2]),
        "yaw": (yaw_rate, yaw_excursion, ramp, duration_s),
    }
    offsets = {"x": center[0], "y": center[1], "z": center[2], "yaw": yaw0}
    axes = [_multisine_axis(offsets[a], freqs[a], *limits[a]) for a in names]
    return Reference(*axes)


def _parse_yaw(sec: Section | None):
    if sec is None:
        return TangentYaw()
    kind = sec.string("kind", "tangent", choices=("tangent", "constant", "sinusoid"))
    if kind == "tangent":
        yaw = TangentYaw(sec.number("offset_rad", 0.0))
    elif kind == "constant":
        yaw = SineSum(sec.number("value_rad"))
    else:
        yaw = SineSum(sec.number("offset", 0.0), _sines(sec, "terms"))
    sec.finish()
    return yaw


def _parse_term(sec: Section):
    kind = sec.string("kind", choices=DISTURBANCE_KINDS)
    if kind == "constant":
        term = SineSum(sec.number("value"))
    elif kind == "sine":
        term = Sine(sec.number("amplitude"), sec.number("freq_rad_s"), sec.number("phase_rad", 0.0))
    elif kind == "piecewise":
        breaks = sec.vector("breaks_s")
        values = sec.vector("values")
        if any(b <= a for a, b in zip(breaks, breaks[1:])):
            raise sec.error("breaks_s", "must be strictly increasing")
        if len(values) != len(breaks) + 1:
            raise sec.error("values", f"expected len(breaks_s) + 1 = {len(breaks) + 1} values, got {len(values)}")
        term = Piecewise(breaks, values)
    else:
        term = SignOf(sec.number("amplitude"), SineSum(sec.number("offset", 0.0), _sines(sec, "of")))
    sec.finish()
    return term


def _parse_disturbance(sec: Section | None) -> Disturbance:
    if sec is None:
        return Disturbance()
    terms = tuple(tuple(_parse_term(t) for t in sec.sections(axis)) for axis in AXES)
    sec.finish()
    return Disturbance(terms)


def _parse_plant(sec: Section | None) -> PlantOverride:
    if sec is None:
        return PlantOverride()
    resp_sec = sec.section("autopilot_response", optional=True)
    response = parse_response(resp_sec) if resp_sec is not None else None
    noise_sec = sec.section("sensor_noise", optional=True)
    noise = parse_noise(noise_sec) if noise_sec is not None else None
    given = [k for k in ("xi", "xi_scale", "xi_scale_seed") if sec.has(k)]
    if len(given) > 1:
        raise sec.error(given[1], f"give only one of xi, xi_scale, xi_scale_seed (got {', '.join(given)})")
    override = PlantOverride(response=response)
    if sec.has("xi"):
        override = PlantOverride(xi=sec.vector("xi", N_XI), response=response)
    elif sec.has("xi_scale"):
        override = PlantOverride(xi_scale=sec.vector("xi_scale", N_XI, positive=True), response=response)
    elif sec.has("xi_scale_seed"):
        seed = sec.integer("xi_scale_seed", min=0)
        lo, hi = sec.vector("xi_scale_range", 2, (0.7, 1.3), positive=True)
        if hi < lo:
            raise sec.error("xi_scale_range", "must be [low, high] with low <= high")
        scale = np.random.default_rng(seed).uniform(lo, hi, N_XI)
        override = PlantOverride(xi_scale=tuple(float(s) for s in scale), response=response)
    sec.finish()
    return replace(override, sensor_noise=noise)


def load_scenario(path: str | Path, trajectory: str | Path | None = None) -> ScenarioSpec:
    """The scenario file; with `trajectory` (a CSV), flown along it instead of its reference."""
    if trajectory is not None:
        return with_trajectory(load_scenario(path), trajectory)
    root = Section(path, load_toml(path))
    initial = root.section("initial", optional=True)
    eta0, nu0 = (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)
    if initial is not None:
        eta0 = initial.vector("eta", 4, eta0)
        nu0 = initial.vector("nu", 4, nu0)
        initial.finish()
    duration_s = root.number("duration_s", positive=True)
    reference, start_eta = _parse_reference(root.section("reference"), duration_s)
    if start_eta is not None and initial is None:
        eta0 = start_eta  # a CSV trajectory starts where its first row is
    spec = ScenarioSpec(
        name=root.string("name", Path(path).stem),
        description=root.string("description", ""),
        duration_s=duration_s,
        eta0=eta0,
        nu0=nu0,
        reference=reference,
        disturbance=_parse_disturbance(root.section("disturbance", optional=True)),
        plant=_parse_plant(root.section("plant", optional=True)),
        source=str(path),
    )
    root.finish()
    return spec


__all__ = ["ScenarioSpec", "PlantOverride", "load_scenario", "SpecError"]


def lifted(scenario: ScenarioSpec, by_m: float) -> ScenarioSpec:
    """The scenario moved up by by_m: its start and its reference's z alike (the model, the disturbance
    and so the tracking do not depend on the height; only the clearance from the ground does)."""
    x, y, z, psi = scenario.eta0
    ref = replace(scenario.reference, z=raised(scenario.reference.z, by_m))
    return replace(scenario, eta0=(x, y, z + by_m, psi), reference=ref)
