"""The vehicle file: identified parameters xi (Table 1), offsets (a, b, c), home, noise.

The same file also carries a [controller] table; that table belongs to `offboard`
(see offboard/config.py) and is only tolerated here."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from quadsim.autopilot import ResponseSpec
from quadsim.spec.reader import Section, load_toml

N_XI = 19
M100_XI = (0.6756, 1.0000, 0.6344, 1.0000, 0.4080, 1.0000, 1.0000, 1.0000, 0.2953, 0.5941,
           -0.8109, 1.0000, 0.3984, 0.7040, 1.0000, 0.9365, 1.0000, 1.0000, 0.9752)
FOREIGN_SECTIONS = ("controller",)


@dataclass(frozen=True)
class Home:
    lat_deg: float = 47.397742   # PX4 SITL's default home (Zurich)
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
class VehicleSpec:
    name: str = "dji-m100"
    xi: tuple[float, ...] = M100_XI            # eq. (4)-(6), Table 1
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # (a, b, c) of eq. (1)
    home: Home = field(default_factory=Home)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    response: ResponseSpec = field(default_factory=ResponseSpec)   # [autopilot_response]
    source: str = "<defaults>"

    def with_xi(self, xi) -> "VehicleSpec":
        return replace(self, xi=tuple(float(v) for v in xi))


def parse_vehicle(root: Section) -> VehicleSpec:
    veh = root.section("vehicle")
    xi = veh.vector("xi", N_XI)
    for i in (0, 2, 4):   # xi1, xi3, xi5 are diagonal inertia terms of M: must be > 0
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
        spec = replace(spec, home=Home(home.number("lat_deg", min=-90, max=90),
                                       home.number("lon_deg", min=-180, max=180),
                                       home.number("alt_m", 0.0)))
        home.finish()
    noise = root.section("sensor_noise", optional=True)
    if noise is not None:
        spec = replace(spec, sensor_noise=parse_noise(noise))
    resp = root.section("autopilot_response", optional=True)
    if resp is not None:
        spec = replace(spec, response=parse_response(resp))
    return spec


def parse_noise(sec: Section) -> SensorNoise:
    """[sensor_noise]: standard deviations of what the vehicle reports."""
    out = SensorNoise(sec.number("position_m", 0.0, min=0), sec.number("velocity_m_s", 0.0, min=0),
                      sec.number("yaw_rad", 0.0, min=0), sec.number("yaw_rate_rad_s", 0.0, min=0))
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
