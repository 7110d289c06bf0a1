"""Bad values are refused before any file is touched, and no command replaces an earlier
run's files without --force: experiment --out, run --report, plot --out, record --out."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.telemetry.recording import McapRecorder
from tests.unit.telemetry.test_listener_recording import controller_events
from tests.unit.telemetry.test_schema import sample

QUICK = ["--controllers", "nominal", "--solver", "rti", "--no-figures"]


@pytest.mark.parametrize("value", ["-1", "0", "0.01", "nan", "inf", "-inf"])
def test_experiment_duration_is_checked_before_anything_is_written(value, tmp_path, capsys):
    out = tmp_path / "experiment"
    assert main(["experiment", f"--duration={value}", "--out", str(out), *QUICK]) == 2
    err = capsys.readouterr().err
    assert "--duration" in err and "Traceback" not in err
    assert not out.exists()


def test_experiment_refuses_an_earlier_report_unless_forced(tmp_path, capsys):
    out = tmp_path / "experiment"
    out.mkdir()
    (out / "results.json").write_text('{"earlier": true}\n')
    assert main(["experiment", "--duration", "0.2", "--out", str(out), *QUICK]) == 2
    assert "already holds results.json" in capsys.readouterr().err
    assert json.loads((out / "results.json").read_text()) == {"earlier": True}
    assert main(["experiment", "--duration", "0.2", "--out", str(out), "--force", "--json", *QUICK]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["nominal"]["steps"] == 6
    assert "preparing the NMPC solver" not in cap.err  # --json: no progress on stderr
    assert json.loads((out / "results.json").read_text())["nominal"]["steps"] == 6


def test_experiment_reports_progress_on_stderr(tmp_path, capsys):
    assert main(["experiment", "--duration", "0.2", "--out", str(tmp_path / "e"), *QUICK]) == 0
    cap = capsys.readouterr()
    assert "preparing the NMPC solver (rti): done in" in cap.err
    assert "flying nominal (1/1, 6 steps): done in" in cap.err
    assert "preparing" not in cap.out and "nominal" in cap.out  # the table stays on stdout
    assert "rmse>10s" in cap.out and " nan " not in cap.out  # 0.2 s: no RMSE after 10 s, shown as -


def test_run_refuses_an_earlier_report_before_connecting(tmp_path, capsys):
    report = tmp_path / "flight"
    report.mkdir()
    (report / "adaptive_mod.csv.part").write_text("t\n")  # what a crashed flight left
    assert main(["run", "--report", str(report), "--connect-timeout", "0.1", "--telemetry", "off"]) == 2
    assert "already holds adaptive_mod.csv.part" in capsys.readouterr().err


def test_record_refuses_an_existing_file(tmp_path, capsys):
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"earlier")
    assert main(["record", "--out", str(out), "--duration", "0.1"]) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == b"earlier"


def test_plot_writes_under_results_plot_by_default_and_never_over_earlier_figures(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    drawn = []

    def fake_plot(out, traces):  # where the figures go is the point here, not drawing them
        drawn.append((out, sorted(traces)))
        (out / "errors.png").write_bytes(b"png")
        return [out / "errors.png"]

    monkeypatch.setattr("offboard.commands.plot.plot_traces", fake_plot)
    with McapRecorder(tmp_path / "x.mcap") as rec:
        for seq in range(40):
            for ev in controller_events(
                sample(seq=seq, t_s=seq / 30, status="track"), 1.7e9 + seq / 30, 1.7e9 + seq / 30
            ):
                rec.write(ev)
    assert main(["plot", "x.mcap"]) == 0
    assert not (tmp_path / "x").exists()  # plot x.mcap must not create x/ here
    assert drawn == [(Path("results/plot/x"), ["v1 adaptive_mod"])]
    assert (tmp_path / "results" / "plot" / "x" / "errors.png").is_file()
    assert main(["plot", "x.mcap"]) == 2
    assert "already holds" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.mcap")]) == 2


def test_identify_refuses_an_existing_config(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    out.write_text("# earlier\n")
    assert main(["identify", str(tmp_path / "log.csv"), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "# earlier\n"
