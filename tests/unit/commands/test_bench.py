"""`offboard bench` for a few steps: structure and finite figures (never timing)."""

from __future__ import annotations

import json
import math

import pytest

from flightspec import SpecError
from offboard.cli import main
from offboard.commands.bench import parse_solvers


def test_ipopt_is_always_the_first_row():
    assert parse_solvers("rti") == ["ipopt", "rti"]
    assert parse_solvers("rti,ipopt,rti") == ["ipopt", "rti"]
    with pytest.raises(SpecError):
        parse_solvers("nope")


def test_bench_runs_a_few_steps_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--steps", "4", "--solvers", "rti", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "ipopt" in printed and "rti" in printed
    res = json.loads(out.read_text())
    assert res["baseline"] == "ipopt" and res["steps"] == 4
    assert list(res["solvers"]) == ["ipopt", "rti"]
    for row in res["solvers"].values():
        for key in ("solve_ms", "step_ms"):
            assert set(row[key]) == {"median", "p95", "p99", "max"}
            assert all(math.isfinite(v) and v > 0 for v in row[key].values())
        assert math.isfinite(row["pos_rmse_m"]) and math.isfinite(row["pos_rmse_ratio"])
        assert all(math.isfinite(v) for v in row["speedup_step_ms"].values())
        assert row["failures"] == 0 and row["iterations_median"] >= 1
    assert res["solvers"]["ipopt"]["pos_rmse_ratio"] == 1.0
    for probe in res["forced_failure"].values():
        assert probe["nan_state"] == ["shifted", "hold"]
        assert probe["infeasible"] == ["none", "none"]
        assert "state bounds relaxed" in probe["infeasible_status"]
        assert probe["commands_finite"]


def test_config_rejects_an_unknown_solver(tmp_path):
    from offboard.config import DEFAULT_CONFIG, load_config

    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_CONFIG.read_text().replace('solver = "rti-jit"', 'solver = "nope"'))
    with pytest.raises(SpecError, match="solver"):
        load_config(bad)


def test_bench_reports_step_parts_and_a_saturated_scenario(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--steps", "6", "--solvers", "rti", "--saturated", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "saturated: adaptive_mod on saturation-paper-x1.5" in printed and "step parts" in printed
    res = json.loads(out.read_text())
    for doc in (res, res["saturated"]):
        rti = doc["solvers"]["rti"]["parts_ms"]
        assert set(rti) == {"estimators", "reference", "nmpc", "qp_assembly", "qp_solve", "limits"}
        assert "qp_solve" not in doc["solvers"]["ipopt"]["parts_ms"]  # IPOPT is one call
        for part in rti.values():
            assert all(math.isfinite(v) and v >= 0 for v in part.values())
        # the parts add up to (at most) the whole step
        assert (
            sum(rti[k]["median"] for k in ("estimators", "reference", "nmpc", "limits"))
            <= 1.05 * doc["solvers"]["rti"]["step_ms"]["max"]
        )
    assert res["saturated"]["scenario"] == "saturation-paper-x1.5"
    assert res["saturated"]["forced_failure"] == {}
