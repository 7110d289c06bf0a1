"""The 6-DoF table (docs/results/rigid-body.json, shown in docs/physics-rigid-body.md) is what
benchmarks/rigid_body_table.py flies: one row re-flown here.

Lockstep (controller and RotorPy plant in one process, no clock) is deterministic, so the figures
are held tightly; the row is the design-based file in wind, where mod beats nominal (the claim
docs/physics-rigid-body.md makes)."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from tests.conftest import CONFIG, REPO

pytest.importorskip("rotorpy")


def _table_module():
    spec = importlib.util.spec_from_file_location("rigid_body_table", REPO / "benchmarks" / "rigid_body_table.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("rigid_body_table", module)
    spec.loader.exec_module(module)
    return module


def _readme_row(vehicle: str, air: str) -> dict[str, float]:
    table = json.loads((REPO / "docs" / "results" / "rigid-body.json").read_text())
    rows = [r for r in table["rows"] if r[0].split()[0] == vehicle and r[1] == air]
    assert rows, f"docs/results/rigid-body.json has no 6-DoF row for {vehicle} / {air}"
    cells = [float(c.strip("*").split()[0]) for c in rows[0][2:]]
    return dict(zip(("nominal", "adaptive", "mod", "adaptive_mod"), cells))


@pytest.mark.slow
def test_the_design_file_in_wind_flies_the_readme_figures():
    from offboard.config import load_config
    from offboard.experiment.metrics import summarize

    table = _table_module()
    config = load_config(CONFIG / "vehicles" / "rigid-body-prior.toml")
    row = _readme_row("rigid-body-prior.toml", "wind")
    flown = {}
    for controller in ("nominal", "mod"):
        trace = table.lockstep_flight(controller, "wind", 40.0, config)
        assert not isinstance(trace, str), trace
        flown[controller] = summarize(trace, config.controller.mu_max)["pos_rmse_after_10s_m"]
        assert flown[controller] == pytest.approx(row[controller], rel=0.05), (controller, flown, row)
    assert flown["mod"] < 0.7 * flown["nominal"]  # the observer pays on this plant (0.102 vs 0.186)
