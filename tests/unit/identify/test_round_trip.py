"""Round trip on the eq. (40) plant: a vehicle whose xi differs from the file by seeded factors
in [0.7, 1.3] flies the excitation scenario (in-process, nominal NMPC believing the file's
xi); `identify` recovers xi; the identified config then tracks the paper scenario on that
plant as well as the true xi does.

Tolerances: every identifiable parameter within 0.5 % without noise, within 6 % with
measurement noise on the logged velocities (each twice the README's figure); tracking within 10 %."""

from dataclasses import replace

import numpy as np
import pytest

from flightspec import load_scenario
from flightspec.scenario import PlantOverride
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.metrics import summarize
from offboard.experiment.runner import RunSettings, run_closed_loop
from offboard.identify import IdentifyOptions, flight_log, identify, validate
from tests.conftest import CONFIG

pytestmark = pytest.mark.slow  # a 40 s identification flight and two 25 s paper flights

SEED = 3
ID_SECONDS = 40.0  # of the 60 s excitation: enough, and keeps the test short
TRACK_SECONDS = 25.0
NOISE = (0.05, 0.05, 0.05, 0.02)  # m/s, m/s, m/s, rad/s: a typical EKF's velocity noise


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("roundtrip")
    scen = tmp / "identify_seeded.toml"
    scen.write_text((CONFIG / "scenarios" / "identify.toml").read_text() + f"\n[plant]\nxi_scale_seed = {SEED}\n")
    config = load_config(CONFIG / "m100.toml")
    # the real-time-iteration backend: the same closed loop as IPOPT at a fraction of the cost
    config = replace(config, controller=replace(config.controller, solver="rti"))
    scenario = load_scenario(scen)
    truth = np.array(scenario.plant.apply(config.vehicle.xi))
    trace = run_closed_loop(ControllerKind.NOMINAL, config, scenario, RunSettings(ID_SECONDS))
    return config, truth, trace


def _log(trace, noise=None, seed=0):
    nu = trace.array("nu")
    eta = trace.array("eta")
    if noise is not None:
        rng = np.random.default_rng(seed)
        nu = nu + rng.standard_normal(nu.shape) * np.asarray(noise)
        eta = eta + rng.standard_normal(eta.shape) * np.array([0.02, 0.02, 0.02, 0.01])
        eta[:, 3] = np.angle(np.exp(1j * eta[:, 3]))
    return flight_log("roundtrip", trace.array("t"), eta, nu, trace.array("mu"))


def _table(name, truth, prior, result):
    ok = result.fit.identifiable
    rows = [f"{name}: param  true  identified  err%"]
    for j in range(19):
        err = 100 * (result.fit.xi[j] / truth[j] - 1)
        rows.append(
            f"  xi{j + 1:<3} {truth[j]:8.4f} {result.fit.xi[j]:8.4f} "
            + (f"{err:+6.2f}" if ok[j] else f"(kept prior {prior[j]:.4f})")
        )
    print("\n".join(rows))


def test_round_trip_without_noise(setup):
    config, truth, trace = setup
    prior = np.array(config.vehicle.xi)
    r = identify(_log(trace), prior)
    _table("noise off", truth, prior, r)
    ok = r.fit.identifiable
    assert sorted(np.flatnonzero(~ok)) == [1, 3, 5, 6, 7, 11, 14, 16, 17]
    # twice the README's 0.25 %
    np.testing.assert_allclose(r.fit.xi[ok], truth[ok], rtol=0.005)
    np.testing.assert_allclose(r.timing.delay_s, 0.0, atol=0.01)  # the in-process plant has none


def test_round_trip_with_measurement_noise(setup):
    config, truth, trace = setup
    prior = np.array(config.vehicle.xi)
    r = identify(_log(trace, NOISE), prior, options=IdentifyOptions(delay_s=None))
    _table("noise on", truth, prior, r)
    ok = r.fit.identifiable
    assert sorted(np.flatnonzero(~ok)) == [1, 3, 5, 6, 7, 11, 14, 16, 17]
    # twice the README's 3 %
    np.testing.assert_allclose(r.fit.xi[ok], truth[ok], rtol=0.06)
    np.testing.assert_allclose(r.noise_std, NOISE, rtol=0.15)


def test_identified_config_tracks_as_well_as_the_truth(setup):
    config, truth, trace = setup
    r = identify(_log(trace, NOISE), config.vehicle.xi)
    paper = load_scenario(CONFIG / "scenarios" / "paper.toml")
    paper = replace(paper, plant=PlantOverride(xi=tuple(float(v) for v in truth)))
    rmse, traces = {}, {}
    for name, xi in (("true", truth), ("identified", r.fit.xi)):
        cfg = replace(config, vehicle=config.vehicle.with_xi(xi))
        traces[name] = run_closed_loop(ControllerKind.ADAPTIVE_MOD, cfg, paper, RunSettings(TRACK_SECONDS))
        rmse[name] = summarize(traces[name], cfg.controller.mu_max)["pos_rmse_after_10s_m"]
    print(f"paper scenario {TRACK_SECONDS:g} s, adaptive_mod, pos_rmse_after_10s_m: {rmse}")
    assert rmse["identified"] <= 1.10 * rmse["true"]
    # validation on a different flight (the paper's path, slow and wide): the plant received
    # mu + d (eq. 40), so that is its input here
    tr = traces["identified"]
    val = validate(
        flight_log("paper", tr.array("t"), tr.array("eta"), tr.array("nu"), tr.array("mu") + tr.array("d_true")), r
    )
    print(f"validation on the paper flight: R2 {np.round(val.quality['r2'], 4)}")
    assert min(val.quality["r2"]) > 0.95
