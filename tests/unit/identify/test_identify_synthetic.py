"""Identification on open-loop synthetic flights (milliseconds each): exact recovery,
dead time and lag, unexcited axes, offsets, and the CLI end to end."""

import json

import numpy as np
import pytest

from flightspec.vehicle import M100_XI
from offboard.cli import main as cli_main
from offboard.config import load_config
from offboard.identify import IdentifyOptions, identify
from offboard.identify.report import fit_report, format_table
from tests.conftest import CONFIG
from tests.unit.identify.synth import synthetic_log

TRUTH = np.array(M100_XI) * np.random.default_rng(11).uniform(0.7, 1.3, 19)
# xi2, xi4, xi6, xi7, xi8, xi12, xi15, xi17, xi18: the nine Table 1 gives as 1.0000 (docs/derivation.md 1b)
ZERO_OFFSET_UNIDENTIFIABLE = [1, 3, 5, 6, 7, 11, 14, 16, 17]


@pytest.fixture(scope="module")
def clean():
    return synthetic_log(TRUTH)


def test_noise_free_recovery_and_structural_zeros(clean):
    r = identify(clean, M100_XI, options=IdentifyOptions(max_lag_s=0.0))
    ok = r.fit.identifiable
    assert sorted(np.flatnonzero(~ok)) == ZERO_OFFSET_UNIDENTIFIABLE
    # the synthetic plant integrates at dt/10 with the command exact: 0.5 % covers the filter's quadrature
    np.testing.assert_allclose(r.fit.xi[ok], TRUTH[ok], rtol=5e-3)
    np.testing.assert_array_equal(r.fit.xi[~ok], np.array(M100_XI)[~ok])  # prior kept
    assert all("structurally zero" in r.fit.reasons[j] for j in ZERO_OFFSET_UNIDENTIFIABLE)
    assert min(r.quality["r2"]) > 0.999
    assert r.fit.condition < 10


def test_dead_time_and_lag_are_recovered():
    log = synthetic_log(TRUTH, delay_fine_steps=24, lag_s=0.12, duration_s=30.0)  # 80 ms + 120 ms
    r = identify(log, M100_XI)
    # a lag looks much like a dead time: their sum is sharp (within 10 ms), the split less so
    # (within 20 ms: the search's local refinement stops on the ridge between the two)
    total = np.add(r.timing.delay_s, r.timing.lag_s)
    np.testing.assert_allclose(total, [0.20] * 4, atol=0.01)
    np.testing.assert_allclose(r.timing.delay_s, [0.08] * 4, atol=0.02)
    np.testing.assert_allclose(r.timing.lag_s, [0.12] * 4, atol=0.02)
    assert all(b > a for a, b in zip(r.timing.r2_no_lag, r.timing.r2_with_lag))


def test_pure_dead_time_is_used_in_the_fit():
    log = synthetic_log(TRUTH, delay_fine_steps=15, duration_s=30.0)  # 50 ms
    r = identify(log, M100_XI, options=IdentifyOptions(max_lag_s=0.0))
    np.testing.assert_allclose(r.fit_delay_s, [0.05] * 4, atol=0.003)
    ok = r.fit.identifiable
    np.testing.assert_allclose(r.fit.xi[ok], TRUTH[ok], rtol=5e-3)


def test_unexcited_yaw_names_its_parameters():
    log = synthetic_log(TRUTH, amplitude=(0.4, 0.4, 0.4, 0.0), duration_s=30.0)
    r = identify(log, M100_XI, options=IdentifyOptions(max_lag_s=0.0))
    yaw_terms = [8, 10, 12, 18]  # xi9, xi11, xi13, xi19: need yaw rate / acceleration
    for j in yaw_terms:
        assert not r.fit.identifiable[j] and "not excited in this log" in r.fit.reasons[j], j
        assert r.fit.xi[j] == M100_XI[j]
    for j in (0, 2, 4, 9, 13, 15):  # the other axes still come out
        assert r.fit.identifiable[j]
        assert r.fit.xi[j] == pytest.approx(TRUTH[j], rel=5e-3)
    table = format_table(fit_report(r, None, {}))
    assert (
        "not identifiable from this log (prior kept): xi2, xi4, xi6, xi7, xi8, xi9, xi11, xi12, xi13, xi15, "
        "xi17, xi18, xi19"
    ) in table
    xi19 = next(line for line in table.splitlines() if line.startswith("xi19 "))
    assert "kept prior: not excited in this log: yaw rate RMS 0 rad/s (needs >= 0.05)" in xi19


def test_offsets_make_more_parameters_identifiable_but_never_xi8():
    ab = (0.3, -0.2)
    log = synthetic_log(TRUTH, offset_ab=ab, duration_s=30.0)
    r = identify(log, M100_XI, ab, IdentifyOptions(max_lag_s=0.0))
    assert not r.fit.identifiable[7] and "xi9 takes the sum" in r.fit.reasons[7]
    assert sorted(np.flatnonzero(~r.fit.identifiable)) == [7]
    # xi9 absorbs xi8 (a^2 + b^2): compare the sum
    ab2 = ab[0] ** 2 + ab[1] ** 2
    assert r.fit.xi[8] + M100_XI[7] * ab2 == pytest.approx(TRUTH[8] + TRUTH[7] * ab2, rel=5e-3)
    others = [j for j in range(19) if j not in (7, 8)]
    # the a-, b- and omega^2 columns are weaker than the main ones: 3 %
    np.testing.assert_allclose(r.fit.xi[others], TRUTH[others], rtol=3e-2)


def test_cli_writes_a_loadable_config_report_and_figure(tmp_path, capsys):
    log = synthetic_log(TRUTH, duration_s=20.0)
    csv = tmp_path / "flight.csv"
    header = [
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
    seg = log.segments[0]
    rows = np.column_stack([seg.t, seg.eta, seg.nu, seg.mu_values])
    np.savetxt(csv, rows, delimiter=",", header=",".join(header), comments="", fmt="%.9g")
    out = tmp_path / "mine.toml"
    rc = cli_main(["identify", str(csv), "--out", str(out), "--validate", str(csv), "--delay", "0"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "not identifiable from this log (prior kept): xi2, xi4, xi6, xi7, xi8, xi12, xi15, xi17, xi18" in text
    cfg = load_config(out)
    ok = [j for j in range(19) if j not in ZERO_OFFSET_UNIDENTIFIABLE]
    np.testing.assert_allclose(np.array(cfg.vehicle.xi)[ok], TRUTH[ok], rtol=1e-2)
    assert cfg.controller == load_config(CONFIG / "m100.toml").controller  # everything else kept
    report = json.loads(out.with_suffix(".fit.json").read_text())
    assert report["not_identifiable"] == ["xi2", "xi4", "xi6", "xi7", "xi8", "xi12", "xi15", "xi17", "xi18"]
    assert all(a["validation_accel_r2"] > 0.99 for a in report["axes"])
    assert out.with_suffix(".fit.png").stat().st_size > 10_000


def test_cli_offsets_are_written_with_the_xi_they_belong_to(tmp_path, capsys):
    ab = (0.3, -0.2)
    log = synthetic_log(TRUTH, offset_ab=ab, duration_s=20.0)
    csv = tmp_path / "flight.csv"
    header = "t,eta_x,eta_y,eta_z,eta_psi,nu_ul,nu_um,nu_un,nu_w,mu_mu_x,mu_mu_y,mu_mu_z,mu_mu_yaw"
    seg = log.segments[0]
    np.savetxt(
        csv,
        np.column_stack([seg.t, seg.eta, seg.nu, seg.mu_values]),
        delimiter=",",
        header=header,
        comments="",
        fmt="%.9g",
    )
    # a config without offset_m: it is added
    cfg_in = tmp_path / "in.toml"
    cfg_in.write_text(
        (CONFIG / "m100.toml")
        .read_text()
        .replace(
            "offset_m = [0.0, 0.0, 0.0]   # (a, b, c): point of interest from the centre of mass; the paper uses 0\n",
            "",
        )
    )
    out = tmp_path / "mine.toml"
    assert (
        cli_main(
            [
                "identify",
                str(csv),
                "--config",
                str(cfg_in),
                "--out",
                str(out),
                "--offsets",
                "0.3,-0.2",
                "--delay",
                "0",
                "--no-figure",
            ]
        )
        == 0
    )
    cfg = load_config(out)
    assert cfg.vehicle.offset_m == (0.3, -0.2, 0.0)
    assert "not identifiable from this log (prior kept): xi8" in capsys.readouterr().out
    assert cli_main(["identify", str(csv), "--out", str(out), "--offsets", "0.3"]) == 2


def test_an_offboard_record_mcap_is_read_like_the_csv(tmp_path):
    from offboard.telemetry import schema
    from offboard.telemetry.listener import Event
    from offboard.telemetry.recording import McapRecorder
    from tests.unit.telemetry.test_schema import sample

    log = synthetic_log(TRUTH, duration_s=20.0)
    seg = log.segments[0]
    path = tmp_path / "r.mcap"
    with McapRecorder(path) as rec:
        for k in range(len(seg.t)):
            s = sample(
                vehicle_id="v1",
                seq=k,
                t_s=float(seg.t[k]),
                controller="nominal",
                eta=tuple(seg.eta[k]),
                nu=tuple(seg.nu[k]),
                mu=tuple(seg.mu_values[k]),
            )
            for topic, payload in schema.encode_step(s, 100.0 + seg.t[k]).items():
                rec.write(
                    Event(
                        "data",
                        schema.key("offboard", "v1", topic),
                        "offboard",
                        "v1",
                        topic,
                        payload,
                        100.0 + seg.t[k],
                        raw=schema.dumps(payload),
                    )
                )
    out = tmp_path / "mine.toml"
    assert cli_main(["identify", str(path), "--out", str(out), "--delay", "0", "--no-figure"]) == 0
    ok = [j for j in range(19) if j not in ZERO_OFFSET_UNIDENTIFIABLE]
    np.testing.assert_allclose(np.array(load_config(out).vehicle.xi)[ok], TRUTH[ok], rtol=1e-2)
    assert cli_main(["identify", str(path), "--out", str(out), "--trace", "v2 mod"]) == 2
