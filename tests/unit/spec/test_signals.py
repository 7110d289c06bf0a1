"""References and disturbances: the paper's profiles and analytic derivatives."""

from pathlib import Path

import numpy as np
import pytest

from flightspec import load_scenario

REPO = Path(__file__).resolve().parents[3]
SCEN = REPO / "config" / "scenarios"


def test_paper_disturbance_matches_eq_41():
    d = load_scenario(SCEN / "paper.toml").disturbance
    t = np.array([0.0, 4.99, 5.0, 12.0, 17.0, 24.9, 25.0, 30.0, 50.0])
    v = d.value(t)
    np.testing.assert_allclose(v[:, 0], [0, 0, 2, 0.5, -1.8, 1.5, 0, 0, 0])
    np.testing.assert_allclose(v[:, 1], 2 * np.sin(0.1 * t) + 1.5 * np.cos(0.06 * t), atol=1e-12)
    np.testing.assert_allclose(v[:, 2], 2 * np.sin(0.05 * t) + 2 * np.cos(0.025 * t), atol=1e-12)
    np.testing.assert_allclose(v[:, 3], 1.5 * np.sign(0.2 * np.sin(0.04 * t) + 3 * np.cos(0.04 * t)))


def test_paper_reference_matches_table_2():
    ref = load_scenario(SCEN / "paper.toml").reference
    t = np.linspace(0, 60, 301)
    s = ref.sample(t)
    np.testing.assert_allclose(s.eta[:, 0], 4 * np.sin(0.12 * t) + 3, atol=1e-12)
    np.testing.assert_allclose(s.eta[:, 1], 4 * np.sin(0.24 * t), atol=1e-12)
    np.testing.assert_allclose(s.eta[:, 2], 2 * np.sin(0.24 * t) + 6, atol=1e-12)
    psi = np.arctan2(0.96 * np.cos(0.24 * t), 0.48 * np.cos(0.12 * t))
    np.testing.assert_allclose(np.cos(s.eta[:, 3]), np.cos(psi), atol=1e-12)


@pytest.mark.parametrize("name", ["paper", "lemniscate", "waypoints"])
def test_reference_derivatives_match_finite_differences(name):
    ref = load_scenario(SCEN / f"{name}.toml").reference
    t = np.linspace(0.3, 35, 97)
    h = 1e-5
    s, sp, sm = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
    d_eta = sp.eta - sm.eta
    d_eta[:, 3] = np.angle(np.exp(1j * d_eta[:, 3]))
    # central differences of analytic signals: truncation ~h^2, rounding ~1e-16/h
    np.testing.assert_allclose(d_eta / (2 * h), s.eta_dot, atol=1e-5)
    np.testing.assert_allclose((sp.eta_dot - sm.eta_dot) / (2 * h), s.eta_ddot, atol=1e-4)


def test_plant_override_by_seed_is_reproducible(tmp_path):
    text = (SCEN / "hover.toml").read_text() + "\n[plant]\nxi_scale_seed = 7\n"
    p = tmp_path / "s.toml"
    p.write_text(text)
    a, b = load_scenario(p).plant, load_scenario(p).plant
    assert a.xi_scale == b.xi_scale and all(0.7 <= s <= 1.3 for s in a.xi_scale)
