"""The result tables in README.md and docs/**/*.md are generated from committed results files
(docs/results/**/*.json, each holding the output of the command in its `_meta.command_line`) by
scripts/readme_tables.py; this holds every file to them."""

from __future__ import annotations

import importlib.util
import json
import shlex

import pytest

from offboard.cli import build_parser
from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("readme_tables", REPO / "scripts" / "readme_tables.py")
readme_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_tables)


def test_readme_tables_match_their_results_files(capsys):
    assert readme_tables.main([]) == 0, capsys.readouterr().out
    assert len(readme_tables.blocks((REPO / "README.md").read_text())) >= 3


def test_every_doc_is_checked_and_the_docs_hold_the_measured_tables():
    files = readme_tables.doc_files()
    assert REPO / "README.md" in files and REPO / "docs" / "README.md" in files
    assert REPO / "docs" / "results" / "README.md" in files  # nested folders too
    kinds = {m["kind"] for path in files for m in readme_tables.blocks(path.read_text())}
    assert set(readme_tables.KINDS) <= kinds, set(readme_tables.KINDS) - kinds


def test_a_changed_figure_is_caught(tmp_path, capsys):
    doc = REPO / "docs" / "experiment.md"
    text = doc.read_text()
    row = next(line for line in text.splitlines() if line.startswith("nominal ") and line.count("/") >= 3)
    cells = row.split()
    edited_row = row.replace(cells[2], "9.999", 1)  # the rmse after 10 s of the first table's nominal row
    edited = text.replace(row, edited_row, 1)
    assert edited != text
    (tmp_path / "experiment.md").write_text(edited)
    assert readme_tables.main(["--readme", str(tmp_path / "experiment.md")]) == 1
    assert "-" + edited_row in capsys.readouterr().out


def test_a_changed_cell_of_a_stored_table_is_caught(tmp_path, capsys):
    text = (REPO / "docs" / "benchmarks.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| none (back to back) |"))
    edited_row = row.replace("| none (back to back) | ", "| none (back to back) | 9", 1)
    (tmp_path / "benchmarks.md").write_text(text.replace(row, edited_row, 1))
    assert readme_tables.main(["--readme", str(tmp_path / "benchmarks.md")]) == 1
    assert "-" + edited_row in capsys.readouterr().out


def test_write_regenerates_an_emptied_block(tmp_path):
    text = (REPO / "README.md").read_text()
    m = readme_tables.blocks(text)[0]
    emptied = text.replace(m.group(0), m.group(0).split("\n", 1)[0] + "\n<!-- /table -->\n", 1)
    (tmp_path / "README.md").write_text(emptied)
    assert readme_tables.main(["--write", "--readme", str(tmp_path / "README.md")]) == 0
    assert (tmp_path / "README.md").read_text() == text


def _results_files():
    return sorted((REPO / "docs" / "results").rglob("*.json"))


@pytest.mark.parametrize("path", _results_files(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_results_files_name_the_command_that_made_them(path):
    meta = json.loads(path.read_text())["_meta"]
    words = shlex.split(meta["command_line"].replace("|", " "))
    if words[0] == "offboard":
        subcommands = next(a for a in build_parser()._actions if a.dest == "command").choices
        assert words[1] in subcommands, path
    else:
        assert words[0] == "python", path
        assert (REPO / words[1]).is_file() if words[1].endswith(".py") else words[1] == "-m", path
    assert "/work/" not in json.dumps(meta), path  # paths relative to the repository


def test_a_stored_table_has_its_conditions_and_whole_rows():
    for path in _results_files():
        doc = json.loads(path.read_text())
        if "rows" in doc or "lines" in doc:
            assert doc["_meta"].get("measured"), path
        for row in doc.get("rows", []):
            assert len(row) == len(doc["columns"]), (path, row)
