"""`offboard bench --fleet 1`: one sitl-plant + offboard run pair over loopback UDP, briefly."""

from __future__ import annotations

import json
import math

import pytest

from offboard.cli import main


@pytest.mark.slow
@pytest.mark.integration
def test_fleet_of_one_reports_timing_and_memory(tmp_path, capsys):
    out = tmp_path / "fleet.json"
    code = main(
        [
            "bench",
            "--fleet",
            "1",
            "--fleet-duration",
            "3",
            "--fleet-dir",
            str(tmp_path / "fleet"),
            "--fleet-solver",
            "rti",
            "--json",
            str(out),
        ]
    )
    res = json.loads(out.read_text())
    assert code == 0, res
    (pair,) = res["pairs"]
    assert pair["stop_reason"] == "completed"
    assert pair["track_steps"] >= 80  # 3 s at 30 Hz, give or take the start
    # one pair for 3 s misses none on an idle host; the bound leaves room for a load spike on a
    # shared CI machine (the suite beside real autopilots)
    assert pair["deadline_misses"] <= 8, pair
    assert math.isfinite(pair["loop_p99_ms"]) and math.isfinite(pair["telemetry_age_p99_ms"])
    for kind in ("offboard run", "sitl-plant"):
        proc = res["processes"][kind]
        assert proc["count"] == 1 and proc["cpu_s"] > 0 and proc["peak_rss_mb_max"] > 10
        # its share of a core while flying (a few %): start-up excluded, so below the total's
        share = proc["steady_core_share_each_mean"]
        assert share is None or 0.0 < share < 0.5, share
    # the bare 30 Hz timer ran beside the pair over the flight's window (3 s: ~90 wake-ups)
    host = res["host_baseline"]
    assert 60 <= host["periods"] <= 120 and host["misses"] <= 8, host
    printed = capsys.readouterr().out
    assert "peak RSS" in printed and "host baseline (a bare 30 Hz timer" in printed
