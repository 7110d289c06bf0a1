"""Bad vehicle and scenario files give one clear error naming file, key and problem."""

from pathlib import Path

import pytest

from flightspec import SpecError, load_scenario, load_vehicle
from offboard.config import load_config

REPO = Path(__file__).resolve().parents[3]
M100 = (REPO / "config" / "m100.toml").read_text()
PAPER = (REPO / "config" / "scenarios" / "paper.toml").read_text()


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_files_load():
    cfg = load_config(REPO / "config" / "m100.toml")
    assert cfg.controller.horizon_steps == 30 and cfg.controller.rate_hz == 30
    assert len(cfg.vehicle.xi) == 19 and cfg.vehicle.xi[9] == 0.5941
    load_config(REPO / "config" / "m100-printed-bounds.toml")
    for scenario in (REPO / "config" / "scenarios").glob("*.toml"):
        spec = load_scenario(scenario)
        assert spec.duration_s > 0
    assert load_vehicle(REPO / "config" / "m100.toml").home.lat_deg == pytest.approx(47.397742)


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        (("horizon_steps = 30", "horizon_steps = 30\nhorizn = 3"), "controller.horizn", "unknown key"),
        (("rate_hz = 30.0", 'rate_hz = "fast"'), "controller.rate_hz", "expected a number"),
        (("Q = [1.5, 1.5, 1.5, 1.5]", "Q = [1.5, 1.5, 1.5]"), "controller.Q", "expected 4 numbers, got 3"),
        (("R = [1.0, 1.0, 1.0, 1.0]", "R = [1.0, nan, 1.0, 1.0]"), "controller.R[1]", "must be finite"),
        (("K_o = [6.0, 6.0, 6.0, 6.0]", "K_o = [6.0, 6.0, -1.0, 6.0]"), "controller.observer.K_o[2]", "must be > 0"),
        (('cost = "feedforward"', 'cost = "fancy"'), "controller.cost", "must be one of"),
        (("offset_m = [0.0, 0.0, 0.0]", "offset_m = [0.0, 0.0]"), "vehicle.offset_m", "expected 3 numbers"),
        (("\n[home]\n", "\n[homee]\n"), "homee", "unknown key"),
    ],
)
def test_bad_config_names_file_key_and_problem(tmp_path, edit, key, problem):
    old, new = edit
    assert old in M100
    path = _write(tmp_path, "bad.toml", M100.replace(old, new, 1))
    with pytest.raises(SpecError) as err:
        load_config(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and problem in msg


def test_wrong_xi_length_and_non_positive_inertia(tmp_path):
    text = M100.replace("0.9752]", "0.9752, 1.0]")
    with pytest.raises(SpecError, match=r"vehicle\.xi: expected 19 numbers, got 20"):
        load_config(_write(tmp_path, "a.toml", text))
    text = M100.replace("xi = [0.6756", "xi = [-0.6756")
    with pytest.raises(SpecError, match=r"xi1 = -0.6756 must be > 0"):
        load_vehicle(_write(tmp_path, "b.toml", text))


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(SpecError, match="file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "x.toml", "duration_s = = 3"))


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        (("duration_s = 60.0", "duration_s = -1.0"), "duration_s", "must be > 0"),
        (('kind = "sinusoid"', 'kind = "spiral"'), "reference.kind", "must be one of"),
        (
            ("values = [0.0, 2.0, 0.5, -1.8, 1.5, 0.0]", "values = [0.0, 2.0]"),
            "disturbance.x[0].values",
            "expected len(breaks_s) + 1",
        ),
        (
            ('{ kind = "sine", amplitude = 2.0, freq_rad_s = 0.1 }', '{ kind = "sine", amplitude = 2.0, freq = 0.1 }'),
            "disturbance.y[0]",
            "freq",
        ),
        (("eta = [0.0, 0.0, 1.0, 0.0]", "eta = [0.0, 0.0, 1.0]"), "initial.eta", "expected 4 numbers"),
        (("[initial]", "[plant]\nxi = [1.0]\n[initial]"), "plant.xi", "expected 19 numbers"),
    ],
)
def test_bad_scenario_names_file_key_and_problem(tmp_path, edit, key, problem):
    old, new = edit
    assert old in PAPER
    path = _write(tmp_path, "bad.toml", PAPER.replace(old, new, 1))
    with pytest.raises(SpecError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and problem in msg, msg


def test_cli_reports_bad_config_without_traceback(tmp_path, capsys):
    from offboard.cli import main

    path = _write(tmp_path, "bad.toml", M100.replace("rate_hz = 30.0", "rate_hz = inf"))
    assert main(["experiment", "--config", str(path), "--duration", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "controller.rate_hz" in err and "must be finite" in err and "Traceback" not in err
