"""`offboard watch` shows the live state: a line under the table (80 columns, nothing cut)
or the `live` column."""

from __future__ import annotations

import io

from rich.console import Console

from offboard.commands.watch import VehicleView, build_table, live_text

LIVE = {"state": "moving", "seq": 1766650000123456, "distance_m": 2.3141, "refused": {"goal": {"geofence": 2}}}


def _render(table, width: int) -> str:
    out = io.StringIO()
    Console(file=out, width=width, color_system=None, legacy_windows=False).print(table)
    return out.getvalue()


def test_live_text():
    assert live_text(None) == "-"
    assert live_text(LIVE) == "moving seq 1766650000123456 2.31 m 2 refused"
    assert live_text({"state": "holding"}) == "holding"


def test_live_line_fits_80_columns():
    views = {f"vehicle-{i}": VehicleView(f"vehicle-{i}", alive=True, live=dict(LIVE)) for i in range(2)}
    text = _render(build_table(views, 0.0, "peer, local rendezvous tcp/127.0.0.1:7447"), 80)
    assert "live vehicle-0: moving seq 1766650000123456 2.31 m 2 refused" in text
    assert max(len(line) for line in text.splitlines()) <= 80


def test_live_column_on_request():
    views = {"v0": VehicleView("v0", alive=True, live={"state": "arrived", "seq": 3, "distance_m": 0.04})}
    text = _render(build_table(views, 0.0, "x", ("vehicle", "live")), 80)
    assert "live" in text and "arrived" in text and "live v0:" not in text
