"""CSV trajectories: the spline against finite differences, and every bad file named precisely."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightspec import SpecError, load_scenario
from flightspec.reference import ClampedCubicSpline
from flightspec.trajectory import load_csv_trajectory
from tests.conftest import CONFIG

SURVEY = CONFIG / "trajectories" / "survey.csv"
HEADER = "t_s,x_m,y_m,z_m,yaw_rad\n"


def write(tmp_path, text, name="traj.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_spline_passes_through_knots_at_rest_at_the_ends_and_holds_outside():
    knots, values = [0.0, 1.0, 2.5, 4.0], [1.0, 3.0, -2.0, 0.5]
    s = ClampedCubicSpline.through(knots, values)
    np.testing.assert_allclose(s.derivative(np.array(knots)), values, atol=1e-12)  # interpolates exactly
    np.testing.assert_allclose(s.derivative(np.array([0.0, 4.0]), 1), 0.0, atol=1e-12)  # clamped ends
    np.testing.assert_allclose(s.derivative(np.array([-1.0, 9.0])), [1.0, 0.5])
    for order in (1, 2, 3):
        np.testing.assert_array_equal(s.derivative(np.array([-1.0, 9.0]), order), 0.0)


def test_spline_derivatives_match_finite_differences_and_are_c2_at_the_knots():
    s = ClampedCubicSpline.through([0.0, 0.7, 2.0, 2.4, 5.0], [0.0, 1.0, 0.2, 0.4, 3.0])
    t = np.linspace(0.05, 4.95, 37)
    h = 1e-6
    for order in (1, 2, 3):
        fd = (s.derivative(t + h, order - 1) - s.derivative(t - h, order - 1)) / (2 * h)
        # central differences of a cubic: error ~h^2 * (third derivative) + rounding ~1e-16/h
        np.testing.assert_allclose(s.derivative(t, order), fd, atol=1e-6 if order < 3 else 2e-4)
    eps = 1e-9
    for k in (0.7, 2.0, 2.4):  # value, slope and curvature continuous across each knot
        for order in (0, 1, 2):
            assert abs(s.derivative(k - eps, order) - s.derivative(k + eps, order)) < 1e-6


def test_example_csv_loads_as_a_smooth_reference_within_the_command_limits():
    traj = load_csv_trajectory(SURVEY)
    assert traj.start_eta == (0.0, 0.0, 3.0, 0.0) and traj.end_s == 25.0
    t = np.linspace(0.0, 25.0, 2501)
    ref = traj.reference.sample(t)
    np.testing.assert_allclose(ref.eta[[0, -1], :3], [[0, 0, 3], [0, 0, 3]], atol=1e-12)
    assert np.max(np.abs(ref.eta_dot[:, :3])) < 1.0  # well inside mu_max = 4 m/s
    # the unwrapped yaw makes one full turn instead of jumping back at +-pi
    assert np.max(np.abs(np.diff(np.unwrap(ref.eta[:, 3])))) < 0.01


def test_scenario_kind_csv_and_the_trajectory_override(tmp_path):
    sc = load_scenario(CONFIG / "scenarios" / "survey-csv.toml")
    assert sc.eta0 == (0.0, 0.0, 3.0, 0.0)  # from the first row
    over = load_scenario(CONFIG / "scenarios" / "hover.toml", trajectory=SURVEY)
    assert over.duration_s == 25.0 and over.eta0 == (0.0, 0.0, 3.0, 0.0)
    assert over.disturbance == load_scenario(CONFIG / "scenarios" / "hover.toml").disturbance
    np.testing.assert_allclose(over.reference.sample(8.0).eta, [4.0, 1.0, 3.5, 0.785], atol=1e-12)
    bad = write(tmp_path, 'duration_s = 5.0\n[reference]\nkind = "csv"\nfile = "nope.csv"\n', "s.toml")
    with pytest.raises(SpecError, match=r"s.toml: reference.file: .*nope.csv: trajectory file not found"):
        load_scenario(bad)


@pytest.mark.parametrize(
    "body, message",
    [
        ("0,0,0,1,0\n2,1,0,1,0\n1,2,0,1,0\n", r"line 4, column t_s: time 1 s does not increase \(previous row 2 s\)"),
        ("0,0,0,1,0\n1,nan,0,1,0\n", r"line 3, column x_m: must be finite, got 'nan'"),
        ("0,0,0,1,0\n1,1,0,abc,0\n", r"line 3, column z_m: not a number: 'abc'"),
        ("0,0,0,1,0\n1,1,0,1\n", r"line 3: 4 values, the header has 5"),
        ("0,0,0,1,0\n", r"1 data row\(s\); a trajectory needs at least 2"),
    ],
)
def test_bad_rows_name_the_file_line_and_column(tmp_path, body, message):
    p = write(tmp_path, HEADER + body)
    with pytest.raises(SpecError, match=message) as err:
        load_csv_trajectory(p)
    assert str(p) in str(err.value)


def test_bad_headers_say_what_is_missing_or_unknown(tmp_path):
    with pytest.raises(SpecError, match=r"line 2: missing column\(s\) yaw_rad"):
        load_csv_trajectory(write(tmp_path, "# comment\nt_s,x_m,y_m,z_m\n0,0,0,1\n1,1,0,1\n"))
    with pytest.raises(SpecError, match=r"unknown or repeated column\(s\) speed"):
        load_csv_trajectory(write(tmp_path, HEADER.strip() + ",speed\n0,0,0,1,0,1\n1,1,0,1,0,1\n"))
    with pytest.raises(SpecError, match="empty"):
        load_csv_trajectory(write(tmp_path, "# nothing\n\n"))


def test_columns_in_any_order_and_yaw_unwrapped(tmp_path):
    p = write(tmp_path, "yaw_rad,t_s,z_m,y_m,x_m\n3.1,0,2,0,0\n-3.1,2,2,0,1\n")
    traj = load_csv_trajectory(p)
    assert traj.points[1, 3] == pytest.approx(-3.1 + 2 * math.pi)  # 0.083 rad on, not a turn back
    np.testing.assert_allclose(traj.reference.sample(2.0).eta[:3], [1.0, 0.0, 2.0])


_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr), st.sampled_from(["", "x", "1e400", " 2 ", "-0"])
)


@settings(max_examples=120, deadline=2000, database=None, suppress_health_check=list(HealthCheck))
@given(st.lists(st.lists(_CELL, min_size=4, max_size=6), max_size=8), st.booleans())
def test_any_table_is_a_finite_smooth_reference_or_a_spec_error(tmp_path_factory, rows, sort_time):
    """Outside input: whatever the cells, the loader accepts a valid trajectory or says why."""
    if sort_time:
        rows = sorted(rows, key=lambda r: r[0])
    p = tmp_path_factory.mktemp("fuzz") / "t.csv"
    p.write_text(HEADER + "".join(",".join(r) + "\n" for r in rows))
    try:
        traj = load_csv_trajectory(p)
    except SpecError as exc:
        assert str(p) in str(exc)
        return
    assert np.all(np.diff(traj.times_s) > 0) and np.all(np.isfinite(traj.points))
    ref = traj.reference.sample(np.linspace(traj.times_s[0] - 1, traj.end_s + 1, 50))
    assert all(np.all(np.isfinite(a)) for a in (ref.eta, ref.eta_dot, ref.eta_ddot))
