"""`offboard identify` writes what it estimated of the autopilot ([autopilot_response]) into the
config it outputs, and says what came from the log and what was kept."""

import numpy as np

from flightspec.vehicle import M100_XI
from offboard.cli import main as cli_main
from offboard.config import load_config
from offboard.identify.core import IdentifyOptions, accel_limits
from tests.conftest import CONFIG
from tests.unit.identify.synth import synthetic_log

TRUTH = np.array(M100_XI) * np.random.default_rng(5).uniform(0.8, 1.2, 19)
HEADER = [
    "t",
    "eta_x",
    "eta_y",
    "eta_z",
    "eta_psi",
    "nu_ul",
    "nu_um",
    "nu_un",
    "nu_w",
    "mu_mu_x",
    "mu_mu_y",
    "mu_mu_z",
    "mu_mu_yaw",
]


def _csv(tmp_path, log):
    path = tmp_path / "flight.csv"
    seg = log.segments[0]
    np.savetxt(
        path,
        np.column_stack([seg.t, seg.eta, seg.nu, seg.mu_values]),
        delimiter=",",
        header=",".join(HEADER),
        comments="",
        fmt="%.9g",
    )
    return path


def test_dead_time_is_written_into_a_file_without_the_table(tmp_path, capsys):
    # 150 ms of dead time (45 fine steps of 1/300 s), an autopilot-like value; m100.toml has no
    # [autopilot_response] at all
    csv = _csv(tmp_path, synthetic_log(TRUTH, delay_fine_steps=45, duration_s=12.0))
    out = tmp_path / "mine.toml"
    assert (
        cli_main(["identify", str(csv), "--config", str(CONFIG / "m100.toml"), "--out", str(out), "--no-figure"]) == 0
    )
    text = capsys.readouterr().out
    cfg = load_config(out)
    # the fit's grid is dt/4 with a parabola through the peak: within 5 ms
    np.testing.assert_allclose(cfg.vehicle.response.dead_time_s, [0.15] * 4, atol=0.005)
    assert cfg.vehicle.response.lag_s == (0.0,) * 4
    assert not np.isfinite(cfg.vehicle.response.accel_max).any()  # never reached, none in the input
    assert "[autopilot_response] written:" in text and "dead_time_s" in text and "from the log" in text
    assert "accel_max" in text and "not written" in text
    assert "kept from" in text and "xi2, xi4, xi6, xi7, xi8, xi12, xi15, xi17, xi18" in text
    assert cfg.controller == load_config(CONFIG / "m100.toml").controller  # everything else kept


def test_limits_of_the_input_file_are_kept_when_the_log_never_reached_them(tmp_path, capsys):
    csv = _csv(tmp_path, synthetic_log(TRUTH, delay_fine_steps=30, duration_s=12.0))
    prior = CONFIG / "vehicles" / "arducopter-like.toml"
    out = tmp_path / "mine.toml"
    assert cli_main(["identify", str(csv), "--config", str(prior), "--out", str(out), "--no-figure"]) == 0
    text = capsys.readouterr().out
    cfg, before = load_config(out), load_config(prior)
    np.testing.assert_allclose(cfg.vehicle.response.dead_time_s, [0.10] * 4, atol=0.005)
    assert cfg.vehicle.response.accel_max == before.vehicle.response.accel_max
    assert cfg.vehicle.response.jerk_max == before.vehicle.response.jerk_max
    assert "kept from the input file" in text


def test_an_acceleration_limit_is_read_only_where_the_log_hit_it():
    t = np.linspace(0, 30, 900)
    asked = np.stack([2.0 * np.sin(t), 0.8 * np.sin(1.3 * t), np.zeros_like(t), np.sin(2 * t)], axis=1)
    measured = asked.copy()
    measured[:, 0] = np.clip(asked[:, 0], -1.2, 1.2)  # x saturated at 1.2 m/s^2
    lim = accel_limits(measured, asked, IdentifyOptions())
    assert lim.reached == (True, False, False, False)
    np.testing.assert_allclose(lim.peak[0], 1.2, rtol=1e-6)
