"""What a crash leaves is read back, and said so: a recording without its footer (a killed
recorder) and a `<controller>.csv.part` spool (a killed `offboard run --report`).

A real 10 s identification flight (in-process) is streamed by a child process through the
same writers `offboard record` and `offboard run --report` use; the child is SIGKILLed, and
`offboard plot` and `offboard identify` read the leftovers."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys

import pytest

from flightspec import load_scenario
from offboard.cli import main
from offboard.config import load_config
from offboard.controllers import ControllerKind
from offboard.experiment.runner import RunSettings, run_closed_loop
from offboard.experiment.trace import read_rows
from tests.conftest import CONFIG, REPO, Proc, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SECONDS = 10.0  # 300 steps: enough for identify's 60-sample minimum, with all axes excited


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = tmp_path_factory.mktemp("flight") / "nominal.csv"
    run_closed_loop(
        ControllerKind.NOMINAL,
        load_config(CONFIG / "m100.toml"),
        load_scenario(CONFIG / "scenarios" / "identify.toml"),
        RunSettings(SECONDS),
    ).write_csv(path)
    return path


@pytest.fixture(scope="module")
def leftovers(flight, tmp_path_factory):
    out = tmp_path_factory.mktemp("crashed")
    child = Proc(
        [sys.executable, "-m", "tests.integration.crash_writer", str(flight), str(out)],
        REPO,
        dict(os.environ, PYTHONUNBUFFERED="1"),
        out.parent / "crash_writer.log",
    )
    assert wait_for(lambda: "written" in child.output(), 60), child.output()
    child.popen.send_signal(signal.SIGKILL)
    child.popen.wait(timeout=10)
    child.stop()
    return out, len(read_rows(flight)["t"])


def test_plot_and_identify_recover_a_recording_without_footer(leftovers, tmp_path, capsys):
    from mcap.reader import make_reader

    out, steps = leftovers
    mcap = out / "flight.mcap"
    with mcap.open("rb") as fh, pytest.raises(Exception):  # noqa: B017 (mcap raises several kinds)
        make_reader(fh).get_summary()  # no footer: what the killed recorder left
    assert main(["plot", str(mcap), "--out", str(tmp_path / "fig")]) == 0
    cap = capsys.readouterr()
    assert "recovered" in cap.err and "without its footer" in cap.err, cap.err
    kept = int(cap.out.split("v0 nominal: ")[1].split()[0])
    # lost: only the 64 KiB chunk being filled (7 topics, ~1.2 kB per step: about 55 steps)
    assert steps - 60 <= kept < steps, (kept, steps)
    assert (tmp_path / "fig" / "errors.png").stat().st_size > 1000
    assert main(["identify", str(mcap), "--out", str(tmp_path / "id.toml"), "--no-figure"]) == 0
    assert "recovered" in capsys.readouterr().out
    assert (tmp_path / "id.toml").is_file()


def test_plot_and_identify_recover_a_csv_part(leftovers, tmp_path, capsys):
    out, steps = leftovers
    part = out / "nominal.csv.part"
    assert part.is_file() and not (out / "nominal.csv").exists()
    assert main(["plot", str(out), "--out", str(tmp_path / "fig")]) == 0
    cap = capsys.readouterr()
    assert "recovered" in cap.err and "nominal.csv.part" in cap.err, cap.err
    kept = int(cap.out.split("nominal: ")[1].split()[0])
    # lost: the rows written since the last flush (every 30 rows) at most
    assert steps - 31 <= kept <= steps, (kept, steps)
    assert main(["identify", str(part), "--out", str(tmp_path / "id.toml"), "--no-figure"]) == 0
    assert "recovered" in capsys.readouterr().out


def test_plot_and_report_write_results_json_for_a_csv_part_alone(leftovers, tmp_path, capsys):
    """A folder a killed `offboard run --report` left (a .csv.part, no results.json) gets its results.json."""
    out, steps = leftovers
    flight = tmp_path / "flight"
    flight.mkdir()
    shutil.copy(out / "nominal.csv.part", flight / "nominal.csv.part")
    assert main(["report", str(flight), "--no-figures"]) == 0
    assert "recovered from an interrupted flight" in capsys.readouterr().err
    r = json.loads((flight / "results.json").read_text())
    assert r["nominal"]["stop_reason"] == "interrupted" and steps - 31 <= r["nominal"]["steps"] <= steps
    assert r["nominal"]["recovered"]["from"] == "nominal.csv.part" and "recovered" in r["_meta"]
    assert main(["report", str(flight)]) == 0  # finished now: left alone
    assert "nothing to recover" in capsys.readouterr().out
    again = tmp_path / "again"
    again.mkdir()
    shutil.copy(out / "nominal.csv.part", again / "nominal.csv.part")
    assert main(["plot", str(again), "--out", str(tmp_path / "fig")]) == 0
    assert "recovered from an interrupted flight" in capsys.readouterr().err
    assert json.loads((again / "results.json").read_text())["nominal"]["stop_reason"] == "interrupted"
    assert (tmp_path / "fig" / "errors.png").is_file()
