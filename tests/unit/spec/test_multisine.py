"""The excitation reference (kind = "multisine"): limits hold, rest at both ends, exact
derivatives, strict validation."""

from pathlib import Path

import numpy as np
import pytest

from flightspec import SpecError, load_scenario
from flightspec.signals import Sine, SineSum, Tapered

REPO = Path(__file__).resolve().parents[3]
IDENTIFY = REPO / "config" / "scenarios" / "identify.toml"


def test_identify_scenario_respects_its_limits_and_starts_and_ends_at_rest():
    spec = load_scenario(IDENTIFY)
    t = np.linspace(0, spec.duration_s, 120001)  # 2 ms: finer than the 0.05 / w_max grid of the scaling
    s = spec.reference.sample(t)
    center = np.array([0.0, 0.0, 5.0, 0.0])
    excursion = np.abs(s.eta - center).max(axis=0)
    speed = np.abs(s.eta_dot).max(axis=0)
    # limits from the file: speed [1.5, 1.5, 0.8] m/s, 1.2 rad/s; excursion [2.5, 2.5, 1.0] m, 1.0 rad
    assert np.all(speed <= np.array([1.5, 1.5, 0.8, 1.2]) * (1 + 1e-3))
    assert np.all(excursion <= np.array([2.5, 2.5, 1.0, 1.0]) * (1 + 1e-3))
    # and they bind (99 % of a limit, up to the grid's read of the peak)
    bind = np.maximum(speed / [1.5, 1.5, 0.8, 1.2], excursion / [2.5, 2.5, 1.0, 1.0])
    assert np.all(bind > 0.98)
    for k in (0, -1):
        np.testing.assert_allclose(s.eta[k], center, atol=1e-12)
        np.testing.assert_allclose(s.eta_dot[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(s.eta_ddot[k], 0.0, atol=1e-12)


def test_tapered_derivatives_match_finite_differences():
    sig = Tapered(SineSum(1.0, (Sine(0.7, 1.3, 0.2), Sine(0.2, 4.1, -1.0))), 3.0, 20.0)
    t = np.linspace(-1, 21, 2001)
    h = 1e-5
    for order in range(3):
        fd = (sig.derivative(t + h, order) - sig.derivative(t - h, order)) / (2 * h)
        # central differences: truncation ~h^2, rounding ~1e-16/h
        np.testing.assert_allclose(fd, sig.derivative(t, order + 1), atol=2e-5)


def _scenario(tmp_path, edit):
    text = IDENTIFY.read_text().replace(*edit)
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        (("yaw = [0.942,", "yaw = [0.314,"), "reference.freqs_rad_s.yaw", "must be distinct"),
        (("x = [0.314, 1.152,", "x = [0.314, 0.33,"), "reference.freqs_rad_s.x", "within the resolution"),
        (("ramp_s = 4.0", "ramp_s = 31.0"), "reference.ramp_s", "must fit in duration_s"),
        (
            ("max_speed_m_s = [1.5, 1.5, 0.8]", "max_speed_m_s = [1.5, 0.0, 0.8]"),
            "reference.max_speed_m_s[1]",
            "must be > 0",
        ),
        (
            ("max_yaw_excursion_rad = 1.0", "max_yaw_excursion_rad = 4.0"),
            "reference.max_yaw_excursion_rad",
            "must be <= 3.14",
        ),
        (("z = [0.733,", "zz = [0.733,"), "reference.freqs_rad_s.zz", "unknown key"),
        (("max_yaw_rate_rad_s = 1.2\n", ""), "reference.max_yaw_rate_rad_s", "missing"),
    ],
)
def test_bad_multisine_names_file_key_and_problem(tmp_path, edit, key, problem):
    path = _scenario(tmp_path, edit)
    with pytest.raises(SpecError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and problem in msg, msg


def test_an_axis_can_be_left_unexcited(tmp_path):
    spec = load_scenario(_scenario(tmp_path, ("yaw = [0.942, 1.990, 3.456, 5.131]", "yaw = []")))
    s = spec.reference.sample(np.linspace(0, 60, 601))
    np.testing.assert_allclose(s.eta[:, 3], 0.0)
    assert np.abs(s.eta_dot[:, 0]).max() > 1.0
