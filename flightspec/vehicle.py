"""The vehicle file: identified parameters xi (Table 1), offsets (a, b, c), home, noise, safety.

The same file also carries a [controller] table; that table belongs to `offboard`
(see offboard/config.py) and is only tolerated here."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from flightspec.autopilot import ResponseSpec
from flightspec.reader import Section, load_toml

N_XI = 19
M100_XI = (
    0.6756,
    1.0000,
    0.6344,
    1.0000,
    0.4080,
    1.0000,
    1.0000,
    1.0000,
    0.2953,
    0.5941,
    -0.8109,
    1.0000,
    0.3984,
    0.7040,
    1.0000,
    0.9365,
    1.0000,
    1.0000,
    0.9752,
)
FOREIGN_SECTIONS = ("controller",)


@dataclass(frozen=True)
class Home:
    lat_deg: float = 47.397742  # PX4 SITL's default home (Zurich)
    lon_deg: float = 8.545594
    alt_m: float = 488.0


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise the vehicle adds to what it reports."""

    position_m: float = 0.0
    velocity_m_s: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0

    @property
    def enabled(self) -> bool:
        return any((self.position_m, self.velocity_m_s, self.yaw_rad, self.yaw_rate_rad_s))


@dataclass(frozen=True)
class Geofence:
    """Where the companion may command the vehicle, in the local ENU frame (metres from home).

    kind "box": x_m = [min, max], y_m = [min, max]; kind "cylinder": center_m = [x, y], radius_m.
    Both have a ceiling z_max_m (height above home); the floor is SafetySpec.min_altitude_m."""

    kind: str
    z_max_m: float
    x_m: tuple[float, float] = (0.0, 0.0)
    y_m: tuple[float, float] = (0.0, 0.0)
    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0

    def contains(self, pos_enu_m) -> bool:
        x, y, z = (float(v) for v in pos_enu_m[:3])
        if z > self.z_max_m:
            return False
        if self.kind == "box":
            return self.x_m[0] <= x <= self.x_m[1] and self.y_m[0] <= y <= self.y_m[1]
        return (x - self.center_m[0]) ** 2 + (y - self.center_m[1]) ** 2 <= self.radius_m**2

    def describe(self) -> str:
        if self.kind == "box":
            return f"box x {list(self.x_m)} m, y {list(self.y_m)} m, up to {self.z_max_m:g} m"
        return f"cylinder r {self.radius_m:g} m around {list(self.center_m)} m, up to {self.z_max_m:g} m"


GUIDED_TIMEOUT_RANGE_S = (0.1, 5.0)


@dataclass(frozen=True)
class SafetySpec:
    """[safety]: the floor no command descends below (a commanded landing excepted), the height a
    vehicle climbs to before it moves sideways when the start is lower, and an optional geofence."""

    min_altitude_m: float = 0.5
    safe_altitude_m: float = 2.5
    geofence: Geofence | None = None
    max_position_error_m: float = 2.0  # the autopilot's horizontal accuracy past which the companion stops
    # ArduPilot's GUID_TIMEOUT while we fly (how long the vehicle keeps flying our last velocity
    # setpoint once we go silent); None: left as the vehicle has it
    guided_timeout_s: float | None = None


LIVE_KEYS = ("speed_m_s", "climb_m_s", "descent_m_s", "accel_m_s2", "yaw_rate_rad_s", "yaw_accel_rad_s2")


@dataclass(frozen=True)
class LiveSpec:
    """[live]: overrides of the limits live input's reference keeps (offboard.live.reference.LiveLimits);
    None: derived from the controller's command bounds times `margin` and [autopilot_response]."""

    margin: float = 0.6
    speed_m_s: float | None = None
    climb_m_s: float | None = None
    descent_m_s: float | None = None
    accel_m_s2: float | None = None
    yaw_rate_rad_s: float | None = None
    yaw_accel_rad_s2: float | None = None


@dataclass(frozen=True)
class VehicleSpec:
    name: str = "dji-m100"
    xi: tuple[float, ...] = M100_XI  # eq. (4)-(6), Table 1
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # (a, b, c) of eq. (1)
    home: Home = field(default_factory=Home)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    response: ResponseSpec = field(default_factory=ResponseSpec)  # [autopilot_response]
    safety: SafetySpec = field(default_factory=SafetySpec)  # [safety], [safety.geofence]
    live: LiveSpec = field(default_factory=LiveSpec)  # [live]
    source: str = "<defaults>"

    def with_xi(self, xi) -> VehicleSpec:
        return replace(self, xi=tuple(float(v) for v in xi))


def parse_vehicle(root: Section) -> VehicleSpec:
    veh = root.section("vehicle")
    xi = veh.vector("xi", N_XI)
    for i in (0, 2, 4):  # xi1, xi3, xi5 are diagonal inertia terms of M: must be > 0
        if xi[i] <= 0:
            raise veh.error("xi", f"xi{i + 1} = {xi[i]} must be > 0 (diagonal of M)")
    spec = VehicleSpec(
        name=veh.string("name", "vehicle"),
        xi=xi,
        offset_m=veh.vector("offset_m", 3, (0.0, 0.0, 0.0)),
        source=root.source,
    )
    veh.finish()
    home = root.section("home", optional=True)
    if home is not None:
        spec = replace(
            spec,
            home=Home(
                home.number("lat_deg", min=-90, max=90),
                home.number("lon_deg", min=-180, max=180),
                home.number("alt_m", 0.0),
            ),
        )
        home.finish()
    noise = root.section("sensor_noise", optional=True)
    if noise is not None:
        spec = replace(spec, sensor_noise=parse_noise(noise))
    resp = root.section("autopilot_response", optional=True)
    if resp is not None:
        spec = replace(spec, response=parse_response(resp))
    safety = root.section("safety", optional=True)
    if safety is not None:
        spec = replace(spec, safety=parse_safety(safety))
    live = root.section("live", optional=True)
    if live is not None:
        spec = replace(spec, live=parse_live(live))
    return spec


def parse_live(sec: Section) -> LiveSpec:
    """[live]: margin (0 < margin <= 1) and any of LIVE_KEYS (each > 0)."""
    out = LiveSpec(
        margin=sec.number("margin", LiveSpec.margin, positive=True, max=1.0),
        **{k: sec.number(k, positive=True) for k in LIVE_KEYS if sec.has(k)},
    )
    sec.finish()
    return out


def parse_safety(sec: Section) -> SafetySpec:
    """[safety]: min_altitude_m, safe_altitude_m, max_position_error_m, guided_timeout_s, optional [safety.geofence]."""
    d = SafetySpec()
    floor = sec.number("min_altitude_m", d.min_altitude_m, min=0.0, max=100.0)
    safe = sec.number("safe_altitude_m", max(d.safe_altitude_m, floor), min=0.0, max=100.0)
    if safe < floor:
        raise sec.error("safe_altitude_m", f"must be >= min_altitude_m ({floor:g}), got {safe:g}")
    max_error = sec.number("max_position_error_m", d.max_position_error_m, min=0.1, max=100.0)
    guided = None
    if sec.has("guided_timeout_s"):  # ArduPilot accepts 0.1 to 5 s
        guided = sec.number("guided_timeout_s", min=GUIDED_TIMEOUT_RANGE_S[0], max=GUIDED_TIMEOUT_RANGE_S[1])
    fence_sec = sec.section("geofence", optional=True)
    fence = parse_geofence(fence_sec, floor) if fence_sec is not None else None
    sec.finish()
    return SafetySpec(floor, safe, fence, max_error, guided)


def _interval(sec: Section, key: str) -> tuple[float, float]:
    lo, hi = sec.vector(key, 2, min=-1e5, max=1e5)
    if not lo < hi:
        raise sec.error(key, f"expected [min, max] with min < max, got [{lo:g}, {hi:g}]")
    return lo, hi


def parse_geofence(sec: Section, floor_m: float) -> Geofence:
    """[safety.geofence]: kind = "box" (x_m, y_m) or "cylinder" (center_m, radius_m), and z_max_m."""
    kind = sec.string("kind", choices=("box", "cylinder"))
    z_max = sec.number("z_max_m", min=-1e5, max=1e5)
    if z_max <= floor_m:
        raise sec.error("z_max_m", f"must be above [safety] min_altitude_m ({floor_m:g} m), got {z_max:g}")
    if kind == "box":
        fence = Geofence("box", z_max, x_m=_interval(sec, "x_m"), y_m=_interval(sec, "y_m"))
        for key in ("center_m", "radius_m"):
            if sec.has(key):
                raise sec.error(key, 'belongs to kind = "cylinder", not "box"')
    else:
        fence = Geofence(
            "cylinder",
            z_max,
            center_m=sec.vector("center_m", 2, min=-1e5, max=1e5),
            radius_m=sec.number("radius_m", positive=True, max=1e5),
        )
        for key in ("x_m", "y_m"):
            if sec.has(key):
                raise sec.error(key, 'belongs to kind = "box", not "cylinder"')
    sec.finish()
    return fence


def parse_noise(sec: Section) -> SensorNoise:
    """[sensor_noise]: standard deviations of what the vehicle reports."""
    out = SensorNoise(
        sec.number("position_m", 0.0, min=0),
        sec.number("velocity_m_s", 0.0, min=0),
        sec.number("yaw_rad", 0.0, min=0),
        sec.number("yaw_rate_rad_s", 0.0, min=0),
    )
    sec.finish()
    return out


def parse_response(sec: Section) -> ResponseSpec:
    """[autopilot_response]: dead_time_s, lag_s, accel_max, jerk_max (4 each; limits may be omitted)."""
    inf4 = (float("inf"),) * 4
    out = ResponseSpec(
        dead_time_s=sec.vector("dead_time_s", 4, (0.0,) * 4, min=0, max=5),
        lag_s=sec.vector("lag_s", 4, (0.0,) * 4, min=0, max=10),
        accel_max=sec.vector("accel_max", 4, positive=True) if sec.has("accel_max") else inf4,
        jerk_max=sec.vector("jerk_max", 4, positive=True) if sec.has("jerk_max") else inf4,
    )
    sec.finish()
    return out


def load_vehicle(path: str | Path) -> VehicleSpec:
    root = Section(path, load_toml(path))
    spec = parse_vehicle(root)
    root.ignore(*FOREIGN_SECTIONS)
    root.finish()
    return spec
