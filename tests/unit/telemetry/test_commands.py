"""The telemetry subcommands' handling of bad input, and the watch table, without a network."""

import time

from offboard.cli import main
from offboard.commands.watch import WIDE, VehicleView, build_table
from offboard.telemetry.listener import StepAssembler
from tests.unit.telemetry.test_listener_recording import controller_events, truth_events
from tests.unit.telemetry.test_schema import sample


def test_plot_rejects_missing_foreign_and_empty_inputs(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope.mcap")]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["plot", str(junk)]) == 2
    assert main(["plot", str(tmp_path)]) == 2  # a directory without CSV traces
    err = capsys.readouterr().err
    assert "no such file" in err and "not a readable MCAP" in err and "no CSV traces" in err


def test_watch_and_record_refuse_bad_endpoints(tmp_path, capsys):
    assert main(["watch", "--json", "--count", "1", "--zenoh-connect", "localhost:7447"]) == 2
    assert main(["record", "--out", str(tmp_path / "r.mcap"), "--zenoh-listen", "tcp/127.0.0.1:notaport"]) == 2
    assert "PROTOCOL/ADDRESS:PORT" in capsys.readouterr().err


def test_watch_table_shows_every_vehicle_with_truth_and_drops():
    from rich.console import Console

    asm = StepAssembler()
    views = {}
    for ev in truth_events("v1", 0, time.time(), (0.5, 0.0, 0.0, 0.0)):
        asm.feed(ev)
    for vid in ("v1", "v2"):
        for seq in range(3):
            for ev in controller_events(sample(vehicle_id=vid, seq=seq), time.time(), time.time()):
                rec = asm.feed(ev)
                if rec:
                    views.setdefault(vid, VehicleView(vid, alive=True)).add(rec)
    console = Console(width=250, record=True)
    console.print(build_table(views, time.time(), "test", WIDE))
    text = console.export_text()
    assert "v1" in text and "v2" in text and "+0.50" in text  # truth column for v1 only
    # |d_hat - d|, one per line: observer (.01,.02,.03,.04), adaptive (0,0,.1,0) vs d (.5,0,0,0)
    assert "0.493" in text and "0.510" in text
    assert views["v1"].steps == 3 and views["v1"].rate_hz(time.time()) > 0
