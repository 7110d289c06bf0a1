"""The README's result tables are generated from committed results files (docs/results/*.json,
each the results.json of the command in its `_meta.command_line`) by scripts/readme_tables.py;
this holds README.md to them."""

from __future__ import annotations

import importlib.util
import json

from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("readme_tables", REPO / "scripts" / "readme_tables.py")
readme_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_tables)


def test_readme_tables_match_their_results_files(capsys):
    assert readme_tables.main([]) == 0, capsys.readouterr().out
    assert len(readme_tables.blocks((REPO / "README.md").read_text())) >= 3


def test_a_changed_figure_is_caught(tmp_path, capsys):
    text = (REPO / "README.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("nominal ") and line.count("/") >= 3)
    cells = row.split()
    edited_row = row.replace(cells[2], "9.999", 1)  # the rmse after 10 s of the first table's nominal row
    edited = text.replace(row, edited_row, 1)
    assert edited != text
    (tmp_path / "README.md").write_text(edited)
    assert readme_tables.main(["--readme", str(tmp_path / "README.md")]) == 1
    assert "-" + edited_row in capsys.readouterr().out


def test_results_files_name_the_command_that_made_them():
    for path in sorted((REPO / "docs" / "results").glob("*.json")):
        meta = json.loads(path.read_text())["_meta"]
        assert meta["command_line"].startswith("offboard experiment "), path
        assert "/work/" not in json.dumps(meta), path  # paths relative to the repository
