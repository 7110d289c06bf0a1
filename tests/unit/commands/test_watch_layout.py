"""`offboard watch` layout: the default view fits 80 terminal columns with nothing cut, at 80,
120 and 200 columns; `--wide` shows every column readably at 200; `--columns` picks a set.

The rows are built the way the live view builds them: StepSamples encoded to the wire schema,
reassembled by the real StepAssembler, rendered by rich into a string of the given width."""

from __future__ import annotations

import io
import json

import pytest
from rich.console import Console

from flightspec import SpecError
from offboard.commands.watch import COLUMNS, COMPACT, WIDE, VehicleView, build_table, parse_columns
from offboard.telemetry import schema
from offboard.telemetry.listener import Event, StepAssembler
from offboard.telemetry.sink import StepSample

NOW = 1000.0


def _views(n_vehicles: int = 3) -> dict[str, VehicleView]:
    assembler = StepAssembler(schema.DEFAULT_PREFIX)
    views = {}
    for v in range(n_vehicles):
        vid = f"vehicle-{v}"
        view = views.setdefault(vid, VehicleView(vid, alive=v != 2, truth_alive=True))
        for seq in range(40):
            t = seq / 30
            sample = StepSample(
                vid,
                seq,
                12.5 + t,
                (-1.234, 22.5, 10.75, -3.1),
                (0.1, -0.2, 0.3, 0.4),
                (-1.0, 22.0, 11.0, 3.1),
                (1.5, -1.5, 0.5, 0.25),
                (1.93, -2.41, 3.52, -1.5),
                (-0.12, 0.0, 0.33, 0.0),
                tuple(range(12)),
                0.25 + 0.01 * seq,
                0.9,
                33.3,
                12.0,
                "adaptive_mod",
                "track:stale" if v == 1 else "track",
                fallback="shifted",
                link="OFFBOARD armed",
            )
            for topic, payload in schema.encode_step(sample, NOW - 1.3 + t).items():
                ev = Event(
                    kind="data",
                    prefix=schema.DEFAULT_PREFIX,
                    vehicle_id=vid,
                    topic=topic,
                    key=schema.key(schema.DEFAULT_PREFIX, vid, topic),
                    payload=json.loads(schema.dumps(payload)),
                    rx_s=NOW - 1.3 + t,
                )
                record = assembler.feed(ev)
                if record is not None:
                    record["truth"] = {
                        "disturbance": {"d": [2.0, -2.5, 3.5, -1.5]},
                        "state": {"eta": [-1.2, 22.4, 10.8, -3.1]},
                    }
                    view.add(record)
    views["v-waiting"] = VehicleView("v-waiting")
    return views


def _render(columns, width: int) -> list[str]:
    console = Console(width=width, file=io.StringIO(), color_system=None, record=True)
    console.print(build_table(_views(), NOW, "peer, tcp/127.0.0.1:7447", columns))
    return console.export_text().splitlines()


def _check_nothing_cut(lines: list[str], columns, width: int) -> None:
    text = "\n".join(lines)
    assert max(len(ln) for ln in lines) <= width
    assert "…" not in text, text
    for name in columns:
        assert all(word in text for word in COLUMNS[name].header.split()), (name, text)
    for vid in ("vehicle-0 +truth", "vehicle-1 +truth", "vehicle-2 +truth (gone)", "v-waiting (gone)"):
        assert vid in text, text


@pytest.mark.parametrize("width", [80, 120, 200])
def test_default_view_fits_without_cutting(width):
    lines = _render(COMPACT, width)
    _check_nothing_cut(lines, COMPACT, width)
    body = "\n".join(lines)
    row = next(ln for ln in lines if "vehicle-0" in ln)
    # 40 steps in 1.3 s, the last at t = 13.8 s; |e_p| 0.606 m; the fallback beside the phase
    for cell in ("30.0", "13.8", "0.606", "0.5/0.6", "track shifted"):
        assert cell in row, row
    assert "track:stale" in body and "shifted" in body


def test_wide_view_is_readable_at_200_columns():
    lines = _render(WIDE, 200)
    _check_nothing_cut(lines, WIDE, 200)
    row = next(ln for ln in lines if "vehicle-0" in ln)
    for cell in ("adaptive_mod", "-0.083", "+1.93 -2.41", "+2.00 -2.50", "0.117", "OFFBOARD armed"):
        assert cell in row, row


def test_wide_view_at_80_columns_is_what_the_issue_saw():
    """The reason for the compact default: all sixteen columns cannot fit 80 columns."""
    text = "\n".join(_render(WIDE, 80))
    assert "…" in text or any(not all(w in text for w in COLUMNS[c].header.split()) for c in WIDE)


def test_columns_option_picks_and_rejects():
    assert parse_columns("vehicle,d_obs, drops") == ("vehicle", "d_obs", "drops")
    with pytest.raises(SpecError, match="unknown column 'speed'"):
        parse_columns("vehicle,speed")
    _check_nothing_cut(_render(parse_columns("vehicle,t,d_obs,d_true"), 80), ("vehicle", "t", "d_obs", "d_true"), 80)
