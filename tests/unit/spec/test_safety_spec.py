"""[safety] and [safety.geofence] in the vehicle file: strict parsing (file + key named), and the
fence's geometry."""

from pathlib import Path

import pytest

from flightspec import SpecError, load_vehicle
from flightspec.vehicle import Geofence, SafetySpec
from offboard.config import load_config

REPO = Path(__file__).resolve().parents[3]
M100 = (REPO / "config" / "m100.toml").read_text()
BOX = '\n[safety]\nmin_altitude_m = 1.0\n[safety.geofence]\nkind = "box"\nx_m = [-5, 5]\ny_m = [-2, 8]\nz_max_m = 12\n'
CYL = '\n[safety.geofence]\nkind = "cylinder"\ncenter_m = [1, 2]\nradius_m = 3\nz_max_m = 10\n'


def _load(tmp_path, extra):
    p = tmp_path / "v.toml"
    p.write_text(M100 + extra)
    return load_config(p).vehicle.safety, p


def test_defaults_without_a_safety_table():
    assert load_vehicle(REPO / "config" / "m100.toml").safety == SafetySpec(0.5, 2.5, None)


def test_box_and_cylinder_parse_and_contain(tmp_path):
    safety, _ = _load(tmp_path, BOX)
    assert safety.min_altitude_m == 1.0 and safety.safe_altitude_m == 2.5
    fence = safety.geofence
    assert fence == Geofence("box", 12.0, x_m=(-5.0, 5.0), y_m=(-2.0, 8.0))
    assert fence.contains((5.0, 8.0, 12.0)) and not fence.contains((5.01, 0, 1)) and not fence.contains((0, 0, 12.1))
    cyl, _ = _load(tmp_path, CYL)
    fence = cyl.geofence
    assert fence.contains((4.0, 2.0, 1.0)) and not fence.contains((4.01, 2.0, 1.0))
    assert not fence.contains((1.0, 2.0, 10.5))
    assert "cylinder r 3 m" in fence.describe()


def test_the_plant_reads_the_same_file(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text(M100 + BOX)
    assert load_vehicle(p).safety.geofence.kind == "box"


@pytest.mark.parametrize(
    "extra, key, problem",
    [
        ("\n[safety]\nmin_altitude_m = -1\n", "safety.min_altitude_m", "must be >= 0"),
        (
            "\n[safety]\nmin_altitude_m = 3\nsafe_altitude_m = 2\n",
            "safety.safe_altitude_m",
            "must be >= min_altitude_m",
        ),
        ("\n[safety]\nfloor = 1\n", "safety.floor", "unknown key"),
        ('\n[safety.geofence]\nkind = "sphere"\nz_max_m = 5\n', "safety.geofence.kind", "must be one of box, cylinder"),
        (
            '\n[safety.geofence]\nkind = "box"\nx_m = [5, -5]\ny_m = [0, 1]\nz_max_m = 5\n',
            "safety.geofence.x_m",
            "min < max",
        ),
        ('\n[safety.geofence]\nkind = "box"\nx_m = [0, 1]\nz_max_m = 5\n', "safety.geofence.y_m", "missing"),
        (
            '\n[safety.geofence]\nkind = "box"\nx_m = [0, 1]\ny_m = [0, 1]\nz_max_m = 0.2\n',
            "safety.geofence.z_max_m",
            "must be above [safety] min_altitude_m",
        ),
        (
            '\n[safety.geofence]\nkind = "cylinder"\ncenter_m = [0, 0]\nradius_m = 0\nz_max_m = 5\n',
            "safety.geofence.radius_m",
            "must be > 0",
        ),
        (
            '\n[safety.geofence]\nkind = "cylinder"\ncenter_m = [0, 0]\nradius_m = 2\nz_max_m = 5\nx_m = [0, 1]\n',
            "safety.geofence.x_m",
            'belongs to kind = "box"',
        ),
        (
            '\n[safety.geofence]\nkind = "cylinder"\ncenter_m = [0, nan]\nradius_m = 2\nz_max_m = 5\n',
            "safety.geofence.center_m[1]",
            "must be finite",
        ),
    ],
)
def test_bad_safety_tables_name_file_and_key(tmp_path, extra, key, problem):
    with pytest.raises(SpecError) as err:
        _load(tmp_path, extra)
    text = str(err.value)
    assert str(tmp_path / "v.toml") in text and key in text and problem in text, text


def test_guided_timeout_is_optional_and_strict(tmp_path):
    assert load_vehicle(REPO / "config" / "m100.toml").safety.guided_timeout_s is None  # left as the vehicle has it
    assert load_vehicle(REPO / "config" / "vehicles" / "arducopter-sitl.toml").safety.guided_timeout_s == 1.0
    safety, _ = _load(tmp_path, "\n[safety]\nguided_timeout_s = 0.5\n")
    assert safety.guided_timeout_s == 0.5 and safety.min_altitude_m == 0.5
    for bad, why in (("0.0", ">= 0.1"), ("9", "<= 5.0"), ('"1"', "expected a number"), ("nan", "finite")):
        with pytest.raises(SpecError) as err:
            _load(tmp_path, f"\n[safety]\nguided_timeout_s = {bad}\n")
        assert "v.toml: safety.guided_timeout_s: " in str(err.value) and why in str(err.value), str(err.value)
